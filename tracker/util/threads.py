"""The threads of the libraries under a take's tracking: for running several takes at once, and
OpenCV's pool under the evidence builder's own workers (``OpenCVOneThread``).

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

import threading
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext

_opencv_lock = threading.Lock()
_opencv_holders = 0  # holds alive (``OpenCVOneThread``)
_opencv_before = 1  # OpenCV's thread count before the first of them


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


class OpenCVOneThread:
    """OpenCV on one thread while an object that runs its own parallel threads lives.

    An ``EvidenceBuilder`` with 2 or more workers builds the cameras in parallel: OpenCV's own
    pool under each camera's calls then only competes with the other workers (its threads
    wait actively). Measured on the shared clips (6 x 640x480, 2 cores, five interleaved runs):
    walk 56.0 -> 58.9 fps, punch 39.6 -> 41.7 fps, the same q to the bit; the process used 1.64
    cores instead of 1.70. The first holder sets OpenCV to one thread, the last ``release``
    restores the count it found; ``release`` is idempotent.
    """

    def __init__(self):
        global _opencv_holders, _opencv_before
        import cv2

        with _opencv_lock:
            if _opencv_holders == 0:
                _opencv_before = cv2.getNumThreads()
                cv2.setNumThreads(1)
            _opencv_holders += 1
        self._held = True

    def release(self) -> None:
        """Give the hold back (OpenCV's count restored when no holder is left)."""
        global _opencv_holders
        import cv2

        with _opencv_lock:
            if not self._held:
                return
            self._held = False
            _opencv_holders -= 1
            if _opencv_holders == 0:
                cv2.setNumThreads(_opencv_before)
