"""The frames ahead of the one being tracked, decoded in the background (``FramePrefetcher``).

The cameras are read by a few threads, each camera always by the same one: PNG decoding
(libpng) and video decoding (FFmpeg) release the GIL, so the cameras of a frame decode in
parallel with each other and with the fit, and a video is read in frame order by one thread at
a time (its decoder is not thread-safe, and reading it in order avoids seeks). The frame loop
uses as many threads as evidence workers: on 2 cores, 6 x 640x480 PNGs with masks, the loop
ran at 17.3 fps with 2 threads against 15.3 with one per camera (medians of 5 interleaved runs),
and 14.5 with one (3 runs). At most ``depth`` frames are read ahead of the last one returned,
so memory stays flat however long the take.
"""

from __future__ import annotations

import threading
from concurrent.futures import Future, ThreadPoolExecutor

from tracker.io.available import AvailableFrame, CameraFrame
from tracker.io.frames import TakeFrames

#: Frames read ahead of the one the loop asked for: one is being tracked while the next
#: decode; two keeps a slow frame's decoding from holding up the next (about 2 x 6 images).
DEPTH = 2


class FramePrefetcher:
    """Reads frames i + 1 .. i + ``depth`` (images and masks, PNG or video) while frame i is
    being tracked, each camera by one of ``threads`` threads.

    Frames are read tolerantly (``TakeFrames.read_camera_available``): ``get`` and ``peek``
    return the images, the masks (or None) and, per camera whose frame or mask is unreadable,
    the reason; what they return does not depend on the threads.

    Args:
        take: the take's frames.
        use_masks: read the masks too (when any camera has them).
        depth: frames read ahead (>= 1).
        stop: frames from this index on are never read ahead (the run's last frame + 1).
        threads: reading threads (None: one per camera); camera k is read by thread k % threads.
    """

    def __init__(
        self,
        take: TakeFrames,
        use_masks: bool = True,
        depth: int = DEPTH,
        stop: int | None = None,
        threads: int | None = None,
    ):
        self.take = take
        self.use_masks = use_masks and any(take.has_masks(n) for n in take.cameras)
        self.depth = max(1, int(depth))
        self.stop = len(take) if stop is None else min(int(stop), len(take))
        n = len(take.cameras) if threads is None else max(1, min(int(threads), len(take.cameras)))
        self._pools = [ThreadPoolExecutor(1, thread_name_prefix=f"read-{k}") for k in range(n)]
        # camera k always on thread k % n: each camera's frames are read in order by one thread
        self._readers = {name: self._pools[k % n] for k, name in enumerate(take.cameras)}
        self._pending: dict[int, dict[str, Future]] = {}
        self._got = -1  # the last frame ``get`` returned
        self._lock = threading.Lock()  # peek may run in a look-ahead thread

    def _submit(self, i: int) -> dict[str, Future]:
        return {
            name: reader.submit(self.take.read_camera_available, name, i, self.use_masks)
            for name, reader in self._readers.items()
        }

    def _result(self, futures: dict[str, Future[CameraFrame]]) -> tuple:
        frame = AvailableFrame.of({name: f.result() for name, f in futures.items()}, self.use_masks)
        return frame.images, frame.masks, frame.problems

    def peek(self, i: int):
        """(images, masks or None, problems) of frame i, which stays to be ``get``; it is read
        now unless it is being read already (a frame ``get`` has returned already is read
        again, and not kept)."""
        with self._lock:
            futures = self._pending.get(i)
            if futures is None:
                futures = self._submit(i)
                if i > self._got:
                    self._pending[i] = futures
        return self._result(futures)

    def get(self, i: int, next_index: int | None = None):
        """(images, masks or None, problems) of frame i; starts reading the frames after it
        (``next_index`` .. ``next_index + depth - 1``, below ``stop``; None: none)."""
        with self._lock:
            futures = self._pending.pop(i, None) or self._submit(i)
            self._got = max(self._got, i)
            for j in list(self._pending):
                if j <= i:  # read ahead for a frame the loop went past: not kept
                    del self._pending[j]
            if next_index is not None:
                for j in range(next_index, min(next_index + self.depth, self.stop)):
                    if j not in self._pending:
                        self._pending[j] = self._submit(j)
        return self._result(futures)

    def close(self) -> None:
        for pool in self._pools:
            pool.shutdown(wait=True, cancel_futures=True)
