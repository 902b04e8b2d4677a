"""The regions of interest of the frame loop, and the next frame's evidence built beside the fit
(masks / background path).

While frame i is fitted, frame i + 1's evidence is built in a background thread (OpenCV and
the compiled kernels release the GIL). Its regions of interest come from the prediction two
frames ahead made *before* frame i's fit (``Tracker.predict(2)`` from the state after frame
i - 1), each box grown by ``pad`` pixels: so that evidence does not depend on frame i's fit,
nor on whether it was built in a thread or afterwards.

When frame i + 1's turn comes, a camera whose box (predicted after frame i's fit, the box the
loop gives) does not lie inside its look-ahead box (+ ``slack``) is built again around that
box: the two-frame prediction was wrong there. That test, too, depends only on the loop's
state. This is the rule of the regions of interest with masks or background subtraction
(``tracker.pipeline.track_take``), whoever builds them: the thread (the default), a separate process
(``tracker.evidence.server``) or the frame loop when its frame asks (``threaded=False``, the
serial path, which builds only the views it uses, with the builder's workers). The results are
the same to the bit in every case, and ``--resume`` (which replays the state up to frame i - 1)
stays exact (``tests/evidence/test_evidence_ahead.py``).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from tracker.errors import OptionError
from tracker.evidence.builder import EvidenceBuilder
from tracker.evidence.evidence import BBox, Evidence

Inputs = Callable[[], tuple[Mapping[str, np.ndarray], Mapping[str, np.ndarray] | None]]
"""Returns a frame's (images, masks or None) per camera name; it may wait for decoding."""


def grow_box(box: BBox | None, pad: float) -> BBox | None:
    """``box`` (x0, y0, x1, y1) pixels grown by ``pad`` pixels on every side (None stays None)."""
    if box is None:
        return None
    return (box[0] - pad, box[1] - pad, box[2] + pad, box[3] + pad)


def holds(outer: BBox | None, inner: BBox | None) -> bool:
    """True when box ``inner`` lies inside box ``outer`` (both pixels; False if either is None)."""
    if outer is None or inner is None:
        return False
    return outer[0] <= inner[0] and outer[1] <= inner[1] and inner[2] <= outer[2] and inner[3] <= outer[3]


class EvidenceAhead:
    """Builds frame i + 1's evidence beside frame i's fit with an ``EvidenceBuilder``.

    Args:
        builder: the evidence builder (its own workers split the cameras).
        pad: pixels added on every side of a two-frame-ahead box (the prediction two frames
            ahead misses by more than one frame ahead); a larger pad rebuilds fewer views but
            makes every region larger.
        slack: a look-ahead view is used when the loop's box lies inside its (grown) box
            grown by this many more pixels, so that the contours stay ``margin - slack``
            pixels inside its region, where the chamfer map is exact (``EvidenceOptions.margin``);
            else the view is built again around the loop's box.
        threaded: build the look-ahead in a background thread; False: when its frame asks
            (the same result, for a one-worker run).
        process: build the look-ahead in a separate process instead
            (``tracker.evidence.server``: no GIL shared with the fit; the same result).
        process_workers: threads of that process's builder.

    Attributes:
        views: views given evidence through ``frame`` with a look-ahead pending.
        rebuilt: of those, views built again around the loop's box.
    """

    def __init__(
        self,
        builder: EvidenceBuilder,
        pad: float = 8.0,
        slack: float = 10.0,
        threaded: bool = True,
        process: bool = False,
        process_workers: int = 1,
    ):
        for name, value in (("pad", pad), ("slack", slack)):
            if not (np.isfinite(value) and value >= 0):
                raise OptionError(f"EvidenceAhead.{name}", "a number of pixels >= 0", value)
        self.builder = builder
        self.pad = float(pad)
        self.slack = float(slack)
        self._server = None
        if process:
            from tracker.evidence.server import EvidenceServer

            self._server = EvidenceServer(builder, process_workers)
        self._pool = ThreadPoolExecutor(1) if threaded and not process else None
        self._job = None
        self.views = 0
        self.rebuilt = 0

    def start(self, frame: int, inputs: Inputs, boxes: Mapping[str, BBox | None]) -> None:
        """Start building ``frame``'s evidence around ``boxes`` (per camera, the box of the
        prediction two frames ahead, pixels), grown by ``pad``; replaces any pending one."""
        self._finish()
        grown = {n: grow_box(b, self.pad) for n, b in boxes.items()}
        if self._server is not None:
            from tracker.evidence.server import ProcessJob

            self._job = ProcessJob(frame, self._server, inputs, grown)
            return
        self._job = _Job(frame, self.builder, inputs, grown)
        if self._pool is not None:
            self._pool.submit(self._job.work)

    def _finish(self) -> None:
        """Complete the pending job (its cameras built here when the thread has not yet)."""
        if self._job is not None:
            self._job.work()
            self._job.wait()

    def frame(
        self,
        frame: int,
        images: Mapping[str, np.ndarray],
        boxes: Mapping[str, BBox | None] | None,
        masks: Mapping[str, np.ndarray] | None = None,
    ) -> dict[str, Evidence]:
        """Evidence of ``frame`` for the frame loop (``tracker.evidence.evidence.EvidenceFn``): its
        look-ahead where that holds the loop's box, else built now around ``boxes``.

        The cameras of the look-ahead that its thread has not started yet are built here, in
        this thread (the same computation).

        Args:
            frame: the frame index.
            images: image per camera name (the cameras returned).
            boxes: the loop's predicted boxes (None: no prediction, whole images).
            masks: mask per camera, or None.
        """
        job, self._job = self._job, None
        usable = job is not None and job.frame == frame and bool(boxes)
        if job is not None:
            if usable:
                job.provide(images, masks)  # not loaded yet (serial): this frame's own inputs
                # the cameras it would build in vain are left unbuilt (their evidence is made
                # around the loop's box below): who builds what changes no value
                job.keep([n for n in images if self._holds(job, n, boxes)])
            else:
                job.keep([])
            job.work(all_at_once=True)
            job.wait()
        if not usable:
            return self.builder.frame(images, boxes, masks, skip_unboxed=True)
        out: dict[str, Evidence] = {}
        redo = []
        for name in images:
            self.views += 1
            if boxes.get(name) is None:
                redo.append(name)  # "no predicted body box", at no cost
            elif self._holds(job, name, boxes) and name in job.done:
                out[name] = job.done[name]
            else:
                redo.append(name)
                self.rebuilt += 1
        if redo:
            again = self.builder.frame(
                {n: images[n] for n in redo},
                {n: boxes.get(n) for n in redo},
                masks and {n: masks[n] for n in redo if n in masks},
                skip_unboxed=True,
            )
            out.update(again)
        return {n: out[n] for n in images}

    def _holds(self, job, name: str, boxes: Mapping[str, BBox | None]) -> bool:
        """True when camera ``name``'s look-ahead box, grown by ``slack``, holds the loop's box."""
        return holds(grow_box(job.boxes.get(name), self.slack), boxes.get(name))

    def close(self) -> None:
        """Stop the background thread or process."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self._server is not None:
            if self._job is not None:
                self._job.work()  # its reply must be read before the process is told to stop
            self._server.close()
            self._server = None
        self._job = None


class _Job:
    """One frame's look-ahead: its cameras are claimed one at a time by whichever thread
    (the background one, or the frame loop's once its fit is done) asks next; each camera's
    evidence is a function of its image and box alone, so who builds it does not matter."""

    def __init__(self, frame: int, builder: EvidenceBuilder, inputs: Inputs, boxes: dict):
        self.frame = frame
        self.builder = builder
        self.inputs = inputs
        self.boxes = boxes
        self.done: dict[str, Evidence] = {}
        self._lock = threading.Lock()
        self._loaded: tuple | None = None
        self._todo: list[str] | None = None
        self._only: set[str] | None = None  # ``keep`` before the inputs were loaded
        self._busy = 0
        self._idle = threading.Condition(self._lock)

    def provide(self, images: Mapping[str, np.ndarray], masks: Mapping[str, np.ndarray] | None) -> None:
        """The frame's (images, masks), when ``inputs`` has not been called yet: the same
        frame, already read by the caller."""
        with self._lock:
            if self._loaded is None:
                self._set(images, masks)

    def keep(self, names) -> None:
        """Build only these cameras from now on (those already claimed are built anyway)."""
        with self._lock:
            if self._todo is not None:
                self._todo = [n for n in self._todo if n in names]
            else:
                self._only = set(names)

    def _set(self, images, masks) -> None:
        self._loaded = (images, masks or {})
        self._todo = [
            n for n in images if self.boxes.get(n) is not None and (self._only is None or n in self._only)
        ]

    def _load(self):
        with self._lock:
            if self._loaded is None:
                self._set(*self.inputs())
            return self._loaded

    def work(self, all_at_once: bool = False) -> None:
        """Build cameras until none is left to claim; ``all_at_once``: claim every camera left
        and build them with the builder's own workers (the frame loop's thread, which has
        nothing else to do; the background thread claims one at a time, beside the fit)."""
        with self._lock:
            if self._loaded is None and self._only is not None and not self._only:
                return  # nothing is wanted of this frame any more: its images are not read
        images, masks = self._load()
        if all_at_once:
            with self._lock:
                names, self._todo = self._todo or [], []
                self._busy += 1
            built: dict[str, Evidence] = {}
            try:
                if names:
                    built = self.builder.frame(
                        {n: images[n] for n in names}, {n: self.boxes[n] for n in names},
                        {n: masks[n] for n in names if n in masks},
                    )  # fmt: skip
            finally:
                with self._lock:
                    self.done.update(built)
                    self._busy -= 1
                    self._idle.notify_all()
            return
        while True:
            with self._lock:
                if not self._todo:
                    return
                name = self._todo.pop(0)
                self._busy += 1
            try:
                ev = self.builder.camera(name, images[name], self.boxes[name], masks.get(name))
            finally:
                with self._lock:
                    self.done[name] = ev
                    self._busy -= 1
                    self._idle.notify_all()

    def wait(self) -> None:
        """Until every claimed camera is built."""
        with self._lock:
            while self._busy:
                self._idle.wait()


def ahead_evidence_fn(
    tracker,
    ahead: EvidenceAhead,
    read: Callable[[int], tuple[Mapping[str, np.ndarray], Mapping[str, np.ndarray] | None]],
    n_frames: int,
):
    """The frame loop's evidence callback (``tracker.evidence.evidence.EvidenceFn``) on frames
    ``0 .. n_frames - 1`` that ``read(i)`` returns as (images, masks or None), with frame
    i + 1's evidence started beside frame i's fit (for frames in memory, e.g. the benchmarks).

    Args:
        tracker: the ``tracker.track.tracker.Tracker`` that calls it (its prediction two frames
            ahead gives the look-ahead's boxes).
        ahead: the look-ahead builder.
        read: frame index -> (images, masks or None).
        n_frames: frames in the take.
    """

    def evidence(i: int, boxes):
        images, masks = read(i)
        out = ahead.frame(i, images, boxes, masks)
        if boxes and i + 1 < n_frames:
            ahead.start(i + 1, lambda: read(i + 1), tracker.predicted_boxes(tracker.predict(steps=2)))
        return out

    return evidence
