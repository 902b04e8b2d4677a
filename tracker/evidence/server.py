"""Frame i + 1's evidence built in a separate process while frame i is fitted.

Threads do not overlap here: the fit and the evidence pipeline are both full of short NumPy and
OpenCV calls that need the GIL between them, so a camera's evidence built in a thread beside the
fit took 4.9-5.7 ms instead of 3.4-3.8 and slowed the fit by about 3 ms (docs/history.md). A process shares no GIL: ``EvidenceServer`` starts one (``spawn``: no fork of a process
that already runs threads), gives it the builder's background models and settings once, and
then, per frame, the images through one block of shared memory and the boxes through a pipe;
the evidence comes back pickled (the silhouette, edges and distance crops, ~0.35 MB a VGA
view). Images are copied into the block by a thread of this process (NumPy copies release the
GIL), so the frame loop only posts the job.

A view's evidence is a function of its image, box, model and settings alone
(``build_evidence``), and its distances are reproducible to the bit whatever the process or its
OpenCV threads (``tracker.evidence.chamfer``), so evidence made by the server is the evidence
the frame loop would have made itself: ``EvidenceAhead(process=True)`` gives the same results as
the serial path (tests/evidence/test_evidence_ahead.py), and ``--resume`` stays exact.

If the server dies, its pending job and every later one are built in this process instead, with
one warning: nothing is lost.
"""

from __future__ import annotations

import os
import secrets
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from multiprocessing import shared_memory
from multiprocessing.connection import Client, Listener

import numpy as np

from tracker.errors import EvidenceError
from tracker.evidence.builder import EvidenceBuilder
from tracker.evidence.chamfer import ChamferMap
from tracker.evidence.evidence import BBox, Evidence

#: (key, shape, dtype string, byte offset) of every array packed into the shared block.
Layout = list[tuple[tuple[str, str], tuple[int, ...], str, int]]


def _pack_layout(arrays: Mapping[tuple[str, str], np.ndarray]) -> tuple[Layout, int]:
    """Where each array goes in the block (64-byte aligned) and the bytes needed."""
    layout, offset = [], 0
    for key, a in arrays.items():
        layout.append((key, tuple(a.shape), a.dtype.str, offset))
        offset += -(-a.nbytes // 64) * 64
    return layout, max(offset, 64)


def _views(buffer, layout: Layout) -> dict[tuple[str, str], np.ndarray]:
    """Arrays of ``layout`` over ``buffer`` (no copy)."""
    out = {}
    for key, shape, dtype, offset in layout:
        count = int(np.prod(shape)) if shape else 1
        out[key] = np.frombuffer(buffer, dtype=np.dtype(dtype), count=count, offset=offset).reshape(shape)
    return out


def _accept(listener: Listener, process: subprocess.Popen, timeout: float = 60.0):
    """The server's connection, or an ``EvidenceError`` if it exits or does not connect in
    ``timeout`` seconds (the listener is polled once a second, so a child that dies at start-up,
    e.g. on an import error printed to stderr, is reported at once)."""

    sock = getattr(getattr(listener, "_listener", None), "_socket", None)  # the stdlib has no public timeout
    if sock is None:
        return listener.accept()
    deadline = time.monotonic() + timeout
    sock.settimeout(1.0)
    while True:
        try:
            conn = listener.accept()
        except TimeoutError:
            if process.poll() is not None or time.monotonic() > deadline:
                process.kill()
                raise EvidenceError(
                    f"the evidence process did not start (exit code {process.poll()}); see its "
                    "messages above, or track without --look-ahead process"
                ) from None
            continue
        except OSError as exc:
            process.kill()
            raise EvidenceError(f"the evidence process did not connect: {exc}") from None
        sock.settimeout(None)
        return conn


def _attach(name: str) -> shared_memory.SharedMemory:
    """Open the frame loop's block without adopting it: before Python 3.13, opening registers
    the block with this process's resource tracker, which would unlink it when this exits."""
    block = shared_memory.SharedMemory(name=name)
    try:
        from multiprocessing import resource_tracker

        resource_tracker.unregister(block._name, "shared_memory")  # noqa: SLF001
    except (ImportError, AttributeError, KeyError):
        pass
    return block


def _split(out: Mapping[str, Evidence]) -> tuple[dict, dict]:
    """Each view's arrays (silhouette, edges, distance) apart from the rest of its evidence."""
    arrays, meta = {}, {}
    for cam, ev in out.items():
        arrays[("silhouette", cam)] = ev.silhouette
        arrays[("edges", cam)] = ev.edges
        if ev.chamfer is not None:
            arrays[("distance", cam)] = ev.chamfer.distance
        chamfer = None if ev.chamfer is None else (ev.chamfer.roi, ev.chamfer.signed)
        meta[cam] = (ev.camera, ev.image_size, ev.roi, ev.reason, ev.keypoints, chamfer)
    return arrays, meta


def _join(meta: Mapping, arrays: Mapping[tuple[str, str], np.ndarray]) -> dict[str, Evidence]:
    """``_split``'s inverse, with the arrays copied out of the shared block."""
    out = {}
    for cam, (camera, image_size, roi, reason, keypoints, chamfer) in meta.items():
        cmap = None
        if chamfer is not None:
            cmap = ChamferMap(roi=chamfer[0], distance=arrays[("distance", cam)].copy(), signed=chamfer[1])
        out[cam] = Evidence(
            camera,
            image_size,
            roi,
            arrays[("silhouette", cam)].copy(),
            arrays[("edges", cam)].copy(),
            cmap,
            reason,
            keypoints,
        )
    return out


def _serve(conn) -> None:
    """The server process: build every job's evidence until told to stop (None); the
    evidence's arrays go back through a block of shared memory that this process owns."""
    import cv2

    backgrounds, options, workers, cv_threads = conn.recv()
    cv2.setNumThreads(cv_threads)
    builder = EvidenceBuilder(backgrounds, options, workers=workers)
    blocks: dict[str, shared_memory.SharedMemory] = {}
    reply: shared_memory.SharedMemory | None = None
    try:
        while True:
            message = conn.recv()
            if message is None:
                break
            name, layout, boxes = message
            wall, cpu = time.perf_counter(), time.process_time()
            try:
                if name not in blocks:
                    for old in blocks.values():
                        old.close()
                    blocks = {name: _attach(name)}
                arrays = _views(blocks[name].buf, layout)
                images = {cam: a for (kind, cam), a in arrays.items() if kind == "image"}
                masks = {cam: a for (kind, cam), a in arrays.items() if kind == "mask"}
                out = {
                    cam: builder.camera(cam, images[cam], boxes[cam], masks.get(cam))
                    for cam in images
                    if boxes.get(cam) is not None
                }
                del arrays, images, masks
                arrays, meta = _split(out)
                layout, size = _pack_layout(arrays)
                if reply is None or reply.size < size:
                    if reply is not None:
                        reply.close()
                        reply.unlink()
                    reply = shared_memory.SharedMemory(create=True, size=2 * size)
                views = _views(reply.buf, layout)
                for key, a in arrays.items():
                    np.copyto(views[key], a)
                del views
                seconds = (time.perf_counter() - wall, time.process_time() - cpu)
                conn.send(("ok", (reply.name, layout, meta), seconds))
            except Exception as exc:  # noqa: BLE001 - sent back and raised by the frame loop
                conn.send(("error", exc, (time.perf_counter() - wall, time.process_time() - cpu)))
    finally:
        for block in blocks.values():
            block.close()
        if reply is not None:
            reply.close()
            reply.unlink()
        builder.close()


class EvidenceServer:
    """A process that builds evidence with a copy of ``builder``'s models and settings.

    Args:
        builder: the frame loop's builder (its background models and options are sent once;
            it also builds what the server cannot).
        workers: threads of the server's own builder (cameras in parallel inside it).
        cv_threads: OpenCV's threads in the server (1: it leaves the other core to the fit).
    """

    def __init__(self, builder: EvidenceBuilder, workers: int = 1, cv_threads: int = 1):
        self.builder = builder
        # A plain child interpreter (``python -m tracker.evidence.server``) that connects back:
        # multiprocessing's ``spawn`` would re-run the caller's main script (a user's script
        # without an ``if __name__ == "__main__"`` guard would start again), and ``fork`` copies
        # a process whose other threads (OpenCV's, the readers') may hold locks.
        authkey = secrets.token_bytes(16)
        listener = Listener(family="AF_UNIX", authkey=authkey)
        path = os.pathsep.join(p for p in sys.path if p)  # this process's imports, e.g. a source tree
        env = dict(os.environ, TRACKER_EVIDENCE_KEY=authkey.hex(), PYTHONPATH=path)
        self._process = subprocess.Popen(
            [sys.executable, "-m", "tracker.evidence.server", listener.address],
            env=env,
            stdin=subprocess.DEVNULL,
        )
        try:
            self._conn = _accept(listener, self._process)
        finally:
            listener.close()
        self._conn.send((builder.backgrounds, builder.options, int(workers), int(cv_threads)))
        self._block: shared_memory.SharedMemory | None = None
        self._reply: shared_memory.SharedMemory | None = None  # the server's, for its replies
        self._sender = ThreadPoolExecutor(1)
        self._lock = threading.Lock()
        self.failed: str | None = None
        #: (wall, CPU) seconds the server spent on each frame, in order
        self.seconds: list[tuple[float, float]] = []

    def submit(self, inputs, boxes: Mapping[str, BBox | None]) -> Future:
        """Post one frame: ``inputs()`` gives its (images, masks or None) per camera, read and
        copied into the shared block by this process's sender thread. The returned future's
        result is the evidence per camera that has a box (``collect``)."""
        return self._sender.submit(self._send, inputs, dict(boxes))

    def _send(self, inputs, boxes):
        images, masks = inputs()
        arrays = {
            ("image", n): np.ascontiguousarray(a) for n, a in images.items() if boxes.get(n) is not None
        }
        arrays.update(
            {("mask", n): np.ascontiguousarray(m) for n, m in (masks or {}).items() if ("image", n) in arrays}
        )
        with self._lock:
            if self.failed is not None:
                return ("local", images, masks, boxes)
            layout, size = _pack_layout(arrays)
            if self._block is None or self._block.size < size:
                if self._block is not None:
                    self._block.close()
                    self._block.unlink()
                self._block = shared_memory.SharedMemory(create=True, size=2 * size)
            views = _views(self._block.buf, layout)
            for key, a in arrays.items():
                np.copyto(views[key], a)
            del views
            try:
                self._conn.send((self._block.name, layout, boxes))
            except (OSError, EOFError) as exc:
                self._fail(f"could not post the frame ({exc})")
                return ("local", images, masks, boxes)
            return ("sent", images, masks, boxes)

    def collect(self, future: Future) -> dict[str, Evidence]:
        """The evidence of a posted frame, per camera that has a box (built here if the server
        failed). Raises what building it raised (``EvidenceError`` naming the camera)."""
        state, images, masks, boxes = future.result()
        if state == "sent":
            try:
                status, payload, seconds = self._conn.recv()
            except (OSError, EOFError) as exc:
                self._fail(f"it stopped ({exc})")
            else:
                self.seconds.append(seconds)
                if status == "error":
                    raise payload
                name, layout, meta = payload
                if self._reply is None or self._reply.name != name.lstrip("/"):
                    if self._reply is not None:
                        self._reply.close()
                    self._reply = _attach(name)
                views = _views(self._reply.buf, layout)
                try:
                    return _join(meta, views)
                finally:
                    del views
        masks = masks or {}
        return {
            n: self.builder.camera(n, images[n], boxes[n], masks.get(n))
            for n in images
            if boxes.get(n) is not None
        }

    def _fail(self, why: str) -> None:
        if self.failed is None:
            self.failed = why
            warnings.warn(
                f"the evidence process failed: {why}; building the evidence in this process from now on",
                stacklevel=3,
            )

    def close(self) -> None:
        """Stop the process and free the shared block."""
        self._sender.shutdown(wait=True)
        try:
            if self.failed is None:
                self._conn.send(None)
        except (OSError, EOFError):
            pass
        try:
            self._process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait(timeout=5)
        self._conn.close()
        if self._reply is not None:
            self._reply.close()
            self._reply = None
        if self._block is not None:
            self._block.close()
            self._block.unlink()
            self._block = None


class ProcessJob:
    """One frame's look-ahead built by an ``EvidenceServer`` (``tracker.evidence.lookahead``'s
    job interface: ``frame``, ``boxes``, ``done``, ``provide``, ``keep``, ``work``, ``wait``)."""

    def __init__(self, frame: int, server: EvidenceServer, inputs, boxes: dict):
        self.frame = frame
        self.boxes = boxes
        self.done: dict[str, Evidence] = {}
        self._server = server
        self._future = server.submit(inputs, boxes)
        self._collected = False

    def provide(self, images, masks) -> None:
        """Nothing to do: the sender thread reads the frame through ``inputs``."""

    def keep(self, names) -> None:
        """Nothing to do: the server builds every camera it was sent."""

    def work(self, all_at_once: bool = False) -> None:
        """Wait for the server's evidence (once); ``all_at_once`` changes nothing here."""
        if not self._collected:
            self._collected = True
            try:
                self.done = self._server.collect(self._future)
            except EvidenceError:
                self.done = {}  # the frame loop builds these views again and raises there

    def wait(self) -> None:
        self.work()


def main(argv: list[str] | None = None) -> None:
    """Entry of the server process: connect back to ``argv[0]`` and serve."""
    address = (argv or sys.argv[1:])[0]
    conn = Client(address, family="AF_UNIX", authkey=bytes.fromhex(os.environ["TRACKER_EVIDENCE_KEY"]))
    try:
        _serve(conn)
    except (EOFError, OSError):
        pass  # the frame loop's process is gone: nothing to serve
    finally:
        conn.close()


if __name__ == "__main__":
    main()
