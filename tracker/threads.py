"""The threads of the libraries under a take's tracking, for running several takes at once.

One take is tracked by one Python thread at about one core (the frame loop is sequential; a
kick take of the batch bench runs at 100-105% CPU in ``tracker track``). Under it, OpenCV
starts a pool of one thread per core (``cv2.getNumThreads()``: 2 here, inside Dask workers too:
Dask's ``OMP_NUM_THREADS=1`` does not reach OpenCV's pthreads pool), OpenBLAS one per core
(Dask's nannies set it to 1, other clusters may not), and the take's own evidence threads
(``RunOptions.workers``). With one take per core those pools only compete for the cores the
other takes use: ``single_threaded`` runs the libraries on one thread for the duration of a
task. The results do not depend on it (``tracker.evidence.chamfer``, "Reproducible to the
bit"); only the time does (docs/batch.md, "What limits the speed-up").
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager, nullcontext


@contextmanager
def single_threaded() -> Iterator[None]:
    """OpenCV and the BLAS on one thread inside the block, restored after it.

    The BLAS is limited through ``threadpoolctl`` (in the ``batch`` extra); without it the BLAS
    keeps the environment's ``OPENBLAS_NUM_THREADS`` (Dask's nannies set it to 1).
    """
    import cv2

    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        blas = nullcontext()
    else:
        blas = threadpool_limits(1)
    before = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        with blas:
            yield
    finally:
        cv2.setNumThreads(before)
