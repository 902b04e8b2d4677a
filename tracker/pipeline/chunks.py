"""Long takes in chunks: frames [s, e) of a take tracked on their own, then stitched.

A take of F frames is cut into chunks starting every ``chunk`` frames; each chunk also tracks
``overlap`` frames into the next one (``plan_chunks``). Each chunk is an ordinary take folder
(``chunk_take``: links to the take's own image and mask files, renumbered from 0), tracked by
``tracker.pipeline.track_take.track_take`` from its own start:

- with a start TRC that covers the take (``init.trc``, ``--init``): the TRC's frame at the
  chunk's first frame, by IK, the body scaled to the whole file (``initial_pose_from_trc``), so
  every chunk has the same body as a sequential run, and chunk 0 is the sequential run's start;
- without one: the automatic start on the chunk's first frames (extra ``video``); the body is
  scaled once, by chunk 0's start, and the other chunks start with that body unscaled, so the
  stitched q belongs to one body.

``stitch`` joins the chunks' results: in each overlap it switches from chunk k to chunk k + 1
at the frame where their keypoints agree best (smallest mean distance), and reports the worst
keypoint jump there (``Seam``). The result folder is the one ``tracker track`` writes, plus
``chunks.json`` (the chunks and the seams) and ``chunks/NNN/`` (each chunk's own result).
A video cannot be linked frame by frame: a chunk of a video take gets its frames decoded into
lossless PNG files (``extract_frames``), the same pixels ``tracker track`` decodes.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from tracker.errors import OptionError, TrackingError
from tracker.pipeline.worker import FrameReporter, one_line, result_state
from tracker.util.threads import single_threaded

#: Frames each chunk tracks into the next one, by default.
OVERLAP = 10
#: A last chunk shorter than this many frames beyond its overlap joins the previous chunk.
MIN_TAIL = 2


def plan_chunks(n_frames: int, chunk: int, overlap: int = OVERLAP) -> list[tuple[int, int]]:
    """The chunks of a take: [(start, end)] frame ranges, end exclusive; chunk k tracks
    ``overlap`` frames into chunk k + 1. A take of at most ``chunk + overlap`` frames is one
    chunk.

    Raises:
        OptionError: ``chunk`` < 2 * ``overlap`` or ``overlap`` < 1.
    """
    if not (isinstance(overlap, int) and overlap >= 1):
        raise OptionError("overlap", "an integer >= 1 (frames)", overlap)
    if not (isinstance(chunk, int) and chunk >= 2 * overlap):
        raise OptionError("chunk", f"an integer >= {2 * overlap} (twice the overlap, frames)", chunk)
    starts = list(range(0, n_frames, chunk))
    while len(starts) > 1 and n_frames - starts[-1] < overlap + MIN_TAIL:
        starts.pop()
    return [(s, min(n_frames, s + chunk + overlap)) if i + 1 < len(starts) else (s, n_frames)
            for i, s in enumerate(starts)]  # fmt: skip


def _frame_files(folder: Path) -> list[Path]:
    """A camera's image (or mask) files in frame order, refusing gaps (a chunk links them)."""
    from tracker.io.sources import list_images

    files = list_images(folder)
    if files and all(p.stem.isdigit() for p in files):
        first = int(files[0].stem)
        for i, p in enumerate(files):
            if int(p.stem) != first + i:
                raise TrackingError(f"{folder}: frame {i} is missing (chunks need gap-free image folders)")
    return files


def chunk_take(take_dir, start: int, end: int, folder) -> Path:
    """A take folder holding frames [start, end) of ``take_dir``, renumbered from 0: symbolic
    links to the take's image and mask files (a video camera's frames decoded into PNG files,
    ``extract_frames``), its background/ folders, its calibration (written as
    calibration.toml) and a take.json with the frame count and the take's rate.

    Raises:
        TrackingError: a camera folder with a gap in its numbering.
        ImageReadError: a video that cannot be decoded up to ``end``.
    """
    from tracker.io.take import open_take

    take_dir, folder = Path(take_dir).resolve(), Path(folder)
    with open_take(take_dir) as opened:
        take = opened.take
        rate = take.frame_rate.hz
    folder.mkdir(parents=True, exist_ok=True)
    take.rig.save(folder / "calibration.toml")
    for camera, video in take.videos.items():
        extract_frames(video, start, end, folder / "images" / camera)
    for kind, mapping in (("images", take.images), ("masks", take.masks)):
        for camera, source in mapping.items():
            files = _frame_files(source)[start:end]
            target = folder / kind / camera
            target.mkdir(parents=True, exist_ok=True)
            for i, path in enumerate(files):
                link = target / f"{i:06d}{path.suffix.lower()}"
                if not link.is_symlink():
                    os.symlink(path, link)
    for camera in take.background:
        link = folder / "background" / camera
        link.parent.mkdir(parents=True, exist_ok=True)
        source = take_dir / "background" / take.folders.get(camera, camera)  # a matched folder name
        if not link.is_symlink():
            os.symlink(source if source.is_dir() else take_dir / "background" / camera, link)
    meta = {"format": "tracker-take", "version": 1, "n_frames": end - start, "rate": rate,
            "cameras": list(take.rig.names), "chunk_of": str(take_dir), "frames": [start, end]}  # fmt: skip
    (folder / "take.json").write_text(json.dumps(meta, indent=2) + "\n")
    return folder


def extract_frames(video, start: int, end: int, folder) -> Path:
    """Frames [start, end) of a video as lossless PNG files ``folder/000000.png`` ..., decoded
    from the first frame on as ``tracker track`` decodes them (no seek: some containers seek
    inexactly), so a chunk sees the very pixels of the whole take. A folder already holding
    every frame is kept (a resumed chunk).

    Raises:
        ImageReadError: the video cannot be opened, or ends before ``end``.
    """
    import cv2

    from tracker.errors import ImageReadError

    folder = Path(folder)
    if len(list(folder.glob("*.png"))) == end - start:
        return folder
    folder.mkdir(parents=True, exist_ok=True)
    capture = cv2.VideoCapture(str(video))
    if not capture.isOpened():
        raise ImageReadError(Path(video), "cannot open video")
    try:
        for index in range(end):
            ok, image = (capture.grab(), None) if index < start else capture.read()
            if not ok or (index >= start and image is None):
                raise ImageReadError(Path(video), f"cannot decode frame {index} (a chunk up to {end})")
            if image is not None:
                path = folder / f"{index - start:06d}.png"
                partial = path.with_name(f".{path.name}")  # a whole file or none
                cv2.imwrite(str(partial), image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
                os.replace(partial, path)
    finally:
        capture.release()
    return folder


def chunk_dir(out_dir, index: int) -> Path:
    """Chunk ``index``'s folder in a chunked result: ``out/chunks/NNN``."""
    return Path(out_dir) / "chunks" / f"{index:03d}"


def track_chunk(take_dir, out_dir, index: int, span: tuple[int, int], *, init_trc=None, options=None,
                body_urdf=None, progress=None) -> dict:  # fmt: skip
    """Track chunk ``index`` (frames ``span``) of a take into ``chunk_dir(out_dir, index)``:
    its take in ``take/``, its result in ``result/`` (skipped when finished, resumed when
    interrupted, as ``tracker batch`` does). ``body_urdf``: the body of an automatic start's
    later chunks (chunk 0's, unscaled). Returns the chunk's summary.json."""
    from dataclasses import replace

    from tracker.body.body import Body
    from tracker.ik.start import initial_pose_from_trc
    from tracker.io.qcsv import q_names, write_q_csv
    from tracker.pipeline.options import RunOptions
    from tracker.pipeline.track_take import track_take

    options = options or RunOptions()
    start, end = span
    folder = chunk_dir(out_dir, index)
    take = chunk_take(take_dir, start, end, folder / "take")
    result = folder / "result"
    state = result_state(result, end - start)
    if state == "finished":
        return json.loads((result / "summary.json").read_text())
    kwargs: dict = {}
    if state == "new" and init_trc is not None:
        body, q0 = initial_pose_from_trc(
            Body.from_urdf(), Path(init_trc), scale=options.scale, frame=start, up=options.init_up
        )
        write_q_csv(folder / "start_q.csv", q0, q_names(body.joint_names))
        kwargs = {"body": body, "init_q": folder / "start_q.csv"}
    elif state == "new" and body_urdf is not None:
        kwargs = {"body": Body.from_urdf(body_urdf)}
        # chunk 0's body is scaled and (RunOptions.calibrate "auto") calibrated already
        options = replace(options, scale=False, calibrate="off")
    return track_take(take, result, options=options, resume=state == "partial", progress=progress, **kwargs)


@dataclass(frozen=True)
class Seam:
    """Where chunk ``index`` hands over to chunk ``index + 1``.

    Attributes:
        index: the earlier chunk.
        frame: the take's first frame taken from the later chunk.
        mean_mm: mean keypoint distance between the two chunks at ``frame``, mm (the smallest
            in the overlap).
        worst_mm: the worst keypoint's distance there, mm: the jump the seam puts in the motion.
        worst_keypoint: that keypoint's name.
    """

    index: int
    frame: int
    mean_mm: float
    worst_mm: float
    worst_keypoint: str


def stitch(out_dir, spans: list[tuple[int, int]], take_dir, wall_s: float | None = None) -> list[Seam]:
    """Join the chunks' results in ``out_dir/chunks/`` into ``out_dir``'s q.csv, keypoints.trc,
    frames.csv, summary.json (plus body.urdf, calibration.toml and run.json of chunk 0, and
    chunks.json). ``wall_s``: the time the chunks took, for summary.json's fps (default: the
    sum of theirs)."""
    from tracker.body.body import Body
    from tracker.io.results import ResultWriter, read_results, row_values
    from tracker.track.record import summarise

    out_dir = Path(out_dir)
    results = [read_results(chunk_dir(out_dir, k) / "result") for k in range(len(spans))]
    for k, (res, (s, e)) in enumerate(zip(results, spans, strict=True)):
        if len(res.frames) != e - s:
            raise TrackingError(
                f"{chunk_dir(out_dir, k)}: {len(res.frames)} frames tracked, the chunk has {e - s}"
            )
    first = chunk_dir(out_dir, 0) / "result"
    body = Body.from_urdf(first / "body.urdf")
    seams, switch = [], [0]
    for k in range(len(spans) - 1):
        a, b = results[k], results[k + 1]
        s_next, e_this = spans[k + 1][0], spans[k][1]
        frames = np.arange(s_next, e_this)
        xa = a.keypoints[frames - spans[k][0]]
        xb = b.keypoints[frames - s_next]
        dist = np.linalg.norm(xa - xb, axis=2)  # (overlap, K) metres
        j = int(np.argmin(dist.mean(axis=1)))
        worst = int(np.argmax(dist[j]))
        seams.append(Seam(k, int(frames[j]), 1e3 * float(dist[j].mean()), 1e3 * float(dist[j, worst]),
                          a.keypoint_names[worst]))  # fmt: skip
        switch.append(int(frames[j]))
    switch.append(spans[-1][1])
    rate = json.loads((first / "run.json").read_text())["rate"]
    writer = ResultWriter(out_dir, body.joint_names, body.keypoint_names, rate)
    try:
        for k, res in enumerate(results):
            for frame in range(switch[k], switch[k + 1]):
                i = frame - spans[k][0]
                writer.write(frame, res.q[i], body.keypoints(res.q[i]), row_values(res.diagnostics[i]))
        wall = wall_s if wall_s is not None else sum(float(r.summary.get("wall_s", 0.0)) for r in results)
        summary = summarise(writer.records, wall)
        summary.update({"take": str(take_dir), "cameras": results[0].summary.get("cameras"), "resumed_from": 0,
                        "chunks": [list(s) for s in spans], "seams": [asdict(s) for s in seams]})  # fmt: skip
        writer.write_summary(summary)
    finally:
        writer.close()
    for name in ("body.urdf", "calibration.toml", "run.json"):
        (out_dir / name).write_bytes((first / name).read_bytes())
    chunks = {
        "chunks": [list(s) for s in spans],
        "switch_frames": switch[1:-1],
        "seams": [asdict(s) for s in seams],
    }
    (out_dir / "chunks.json").write_text(json.dumps(chunks, indent=2) + "\n")
    return seams


def track_chunked(take_dir, out_dir, chunk: int, *, overlap: int = OVERLAP, init_trc=None, options=None,
                  frames: int | None = None, client=None) -> tuple[dict, list[Seam]]:  # fmt: skip
    """Track a take in chunks (see the module) and stitch them into ``out_dir``: the chunks run
    as tasks of ``client`` (a ``distributed.Client``) when given, else one after the other.
    Returns (summary.json, seams)."""
    from tracker.io.take import open_take

    with open_take(take_dir) as opened:
        n = opened.take.n_frames if frames is None else min(int(frames), opened.take.n_frames)
    spans = plan_chunks(n, chunk, overlap)
    t0 = time.perf_counter()
    body_urdf = None
    if init_trc is None and len(spans) > 1:  # the automatic start scales the body once, on chunk 0
        _run(client, track_chunk, take_dir, out_dir, 0, spans[0], options=options)
        body_urdf = chunk_dir(out_dir, 0) / "result" / "body.urdf"
    calls = [(k, span, body_urdf if k > 0 else None) for k, span in enumerate(spans)]
    if client is None:
        for k, span, body in calls:
            track_chunk(take_dir, out_dir, k, span, init_trc=init_trc, options=options, body_urdf=body)
    else:
        futures = [client.submit(track_chunk, take_dir, out_dir, k, span, init_trc=init_trc, options=options,
                                 body_urdf=body, pure=False) for k, span, body in calls]  # fmt: skip
        client.gather(futures)
    seams = stitch(out_dir, spans, take_dir, wall_s=time.perf_counter() - t0)
    return json.loads((Path(out_dir) / "summary.json").read_text()), seams


def _run(client, fn, *args, **kwargs):
    if client is None:
        return fn(*args, **kwargs)
    return client.submit(fn, *args, pure=False, **kwargs).result()


# ---------------------------------------------------------------------------------------------
# tracker batch --chunk N


@dataclass
class ChunkPlan:
    """A take of a batch tracked in chunks (``plan_take``).

    Attributes:
        spans: the chunks' frame ranges (``plan_chunks``).
        auto: the take starts automatically (chunks after the first wait for chunk 0's body).
        finished: its stitched result is already complete (the batch skips it).
        done: per finished chunk, its task's row.
    """

    spans: list[tuple[int, int]]
    auto: bool
    finished: bool = False
    done: dict = field(default_factory=dict)

    def body_urdf(self, job, index: int) -> Path | None:
        """The body chunk ``index`` starts with: None, or chunk 0's (automatic start)."""
        return chunk_dir(job.out_dir, 0) / "result" / "body.urdf" if self.auto and index > 0 else None


def plan_take(job, chunk: int, overlap: int = OVERLAP, frames: int | None = None) -> ChunkPlan | None:
    """How a batch tracks ``job`` (a ``tracker.pipeline.batch.TakeJob``) with ``--chunk``: its plan, or
    None when it fits in one chunk (tracked as a whole)."""
    from tracker.io.take import open_take

    with open_take(job.take_dir) as opened:
        n = opened.take.n_frames if frames is None else min(int(frames), opened.take.n_frames)
    spans = plan_chunks(n, chunk, overlap)
    if len(spans) == 1:
        return None
    finished = (job.out_dir / "chunks.json").is_file() and result_state(job.out_dir, n) == "finished"
    return ChunkPlan(spans, job.init_trc is None, finished)


def run_chunk_task(
    job, index: int, span, options, body_urdf=None, after=None, one_thread: bool = True
) -> dict:
    """On a worker: track chunk ``index`` of a batch's take; a row with ``status`` done or
    error (never raises for the chunk's own fault). ``after``: unused, kept for callers that
    pass chunk 0's future as a Dask dependency (``tracker batch`` now sends an automatic
    start's later chunks once chunk 0 is done). ``one_thread``: OpenCV and the BLAS on one
    thread meanwhile (``tracker.util.threads``)."""
    from contextlib import nullcontext

    t0 = time.perf_counter()
    row = {"status": "done", "chunk": index}
    try:
        with single_threaded() if one_thread else nullcontext():
            summary = track_chunk(job.take_dir, job.out_dir, index, span, init_trc=job.init_trc, options=options,
                                  body_urdf=body_urdf, progress=FrameReporter(f"{job.name}[{index}]"))  # fmt: skip
        row["resumed_from"] = summary.get("resumed_from", 0)
    except Exception as exc:
        row.update(status="error", error=one_line(exc))
    row["time_s"] = time.perf_counter() - t0
    return row


def finish_chunked(job, plan: ChunkPlan) -> dict:
    """Stitch a batch's chunked take once every chunk is done: its batch.csv row."""

    busy = sum(r["time_s"] for r in plan.done.values())
    resumed = sum(1 for r in plan.done.values() if r.get("resumed_from"))
    row = {"take": job.name, "start": job.start, "time_s": f"{busy:.1f}"}
    try:
        seams = stitch(job.out_dir, plan.spans, job.take_dir, wall_s=busy)
        summary = json.loads((job.out_dir / "summary.json").read_text())
    except Exception as exc:
        row.update(status="error", run="", error=f"stitching: {one_line(exc)}")
        return row
    run = f"tracked in {len(plan.spans)} chunks" + (f" ({resumed} resumed)" if resumed else "")
    row.update(status="done", run=run, frames=summary["frames"], flagged_frames=summary["flagged_frames"],
               rms_px=f"{summary['rms_px_mean']:.3f}", fps=f"{summary['fps']:.2f}",
               seam_mm=f"{max(s.worst_mm for s in seams):.1f}")  # fmt: skip
    return row
