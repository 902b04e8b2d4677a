"""Track a whole take folder into a result folder (what ``tracker track`` runs).

The result folder also keeps ``body.urdf`` (the subject-scaled body the run used) and
``calibration.toml``, so that a result can be viewed, exported or resumed on its own. The
settings are ``tracker.pipeline.options.RunOptions`` (also importable from here).
"""

from __future__ import annotations

import json
import shutil
import threading
import time
import warnings
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from tracker.body.body import Body
from tracker.camera.rig import Rig
from tracker.errors import OptionError, TrackingError
from tracker.evidence.builder import Evidence, EvidenceBuilder
from tracker.evidence.lookahead import EvidenceAhead
from tracker.evidence.roi import Roi
from tracker.ik.start import initial_pose_from_trc
from tracker.io.frames import TakeFrames
from tracker.io.qcsv import read_q_csv
from tracker.io.results import ResultWriter, read_resumable, row_values
from tracker.io.take import open_take
from tracker.pipeline.options import SILHOUETTE_SOURCES, RunOptions, options_dict, silhouette_source  # noqa: F401 - re-exported
from tracker.track.record import summarise
from tracker.track.segmenter_loop import predicted_keypoints as _predicted_keypoints
from tracker.track.segmenter_loop import segmenter_models, tracker_options_for
from tracker.track.tracker import FrameOutcome, Tracker


def track_take(
    take_dir,
    out_dir,
    *,
    init_trc=None,
    init_q=None,
    body: Body | None = None,
    options: RunOptions | None = None,
    frames: int | None = None,
    resume: bool = False,
    progress: Callable[[FrameOutcome, int], None] | None = None,
) -> dict:
    """Track every frame of a take and stream the outputs into ``out_dir``.

    A camera frame that is missing, cannot be decoded or has the wrong size mid-take is a
    missing view for that frame (flag "dropped:<camera>", one warning per camera); the take's
    first frame must be readable in every camera.

    Args:
        take_dir: the take folder (docs/formats.md).
        out_dir: the result folder (created).
        init_trc: TRC whose first frame initialises the pose (IK), and scales the body.
        init_q: q.csv whose first row is the initial configuration (of ``body``).
        body: the body (default: the shipped model; with init_trc and scaling, its scaled copy).
        options: run settings.
        frames: track only the first ``frames`` frames.
        resume: continue an interrupted run in ``out_dir`` from its last complete frame; the
            result is the same, bit for bit, as an unbroken run with the same options.
        progress: called after every frame with (outcome, total frames).

    Returns:
        the run's summary (also written to summary.json).
    """
    options = options or RunOptions()
    if frames is not None and not (int(frames) == frames and frames >= 1):
        raise OptionError("frames", "an integer >= 1", frames)
    take_dir, out_dir = Path(take_dir), Path(out_dir)
    opened = open_take(take_dir, options.image_scale, rate=options.rate, cameras=options.cameras)
    take, rig, work_rig = opened.take, opened.take.rig, opened.rig
    if opened.frames.cameras != rig.names:  # cameras without any frame were left out
        rig = Rig(tuple(rig[name] for name in opened.frames.cameras))
        work_rig = Rig(tuple(work_rig[name] for name in opened.frames.cameras))
    if len(rig) < 2:
        opened.close()
        raise TrackingError(
            f"{take_dir}: tracking needs at least two cameras, the calibration has {len(rig)} ({', '.join(rig.names)})"
        )
    segmenters = start_poses = None
    try:
        rate = take.frame_rate  # decided (or refused) before any work
        frames_source = opened.frames
        video = (take_dir / "videos").is_dir()
        source = silhouette_source(frames_source, options.silhouettes, video, options.use_masks)
        n_total = take.n_frames if frames is None else min(int(frames), take.n_frames)
        done = read_resumable(out_dir) if resume else None
        if done is not None and len(done[0]) == 0 and (init_trc is not None or init_q is not None):
            done = None  # stopped before its first frame was written: start again
        if done is not None:
            _check_resume(out_dir, options)
            body = Body.from_urdf(out_dir / "body.urdf")
            if len(done[0]) == 0 or done[1].shape[1] != body.nq:
                raise TrackingError(f"{out_dir}: nothing to resume (q.csv has no complete row for this body)")
            q0 = done[1][0]
        else:
            if resume and init_trc is None and init_q is None and not (out_dir / "body.urdf").is_file():
                raise TrackingError(f"{out_dir}: nothing to resume (no q.csv) and no initial pose given")
            body = body or Body.from_urdf()
            if init_trc is not None:
                body, q0 = initial_pose_from_trc(body, Path(init_trc), scale=options.scale)
            elif init_q is None:
                segmenters = segmenter_models(options, rig.names)  # the loop goes on with them
                body, q0, start_poses = _auto_start(take_dir, rig, body, options, take.n_frames, segmenters)
            elif init_q is not None:
                _, qs, _ = read_q_csv(init_q)
                if qs.shape[0] == 0 or qs.shape[1] != body.nq:
                    raise TrackingError(f"{init_q}: needs rows of {body.nq} q values, got shape {qs.shape}")
                q0 = qs[0]
            calibration = None
            if options.calibrate == "on" or (
                options.calibrate == "auto" and init_trc is None and init_q is None
            ):
                from tracker.pipeline.calibrate_take import calibrate_take

                cal = calibrate_take(
                    take_dir,
                    body,
                    q0,
                    options,
                    source,
                    init_trc=init_trc,
                    segmenters=segmenters,
                    start_poses=start_poses,
                )
                body, q0, calibration = cal.result.body, cal.q0, cal.report
            out_dir.mkdir(parents=True, exist_ok=True)
            if (out_dir / ".resume").is_dir():  # left by an older interrupted resume
                shutil.rmtree(out_dir / ".resume")
            (out_dir / "body.urdf").write_text(body.description.xml)
            # the run uses the body as read back from its own body.urdf, so that a resumed run
            # (which can only read that file) has the very same model
            body = Body.from_urdf(out_dir / "body.urdf")
            rig.save(out_dir / "calibration.toml")
            (out_dir / "run.json").write_text(
                json.dumps(
                    {
                        "options": options_dict(options),
                        "silhouettes": source,
                        "rate": rate.hz,
                        "rate_source": rate.source,
                        **({"calibration": calibration} if calibration else {}),
                    },
                    indent=2,
                )
            )
        # the tracker sees the cameras at the processing resolution; the result keeps the original
        return _track(
            frames_source,
            work_rig,
            body,
            q0,
            out_dir,
            options,
            n_total,
            done,
            progress,
            take_dir,
            rate.hz,
            source,
            opened.scale,
            segmenters if source == "segmenter" else None,
        )
    finally:
        opened.close()


def _auto_start(take_dir: Path, rig: Rig, body: Body | None, options: RunOptions, n_frames: int, models=None):
    """Body, first pose and (frames, configurations) of the start frames, from the take's
    first frames' detected keypoints (no TRC); ``models``: the run's segmenters
    (``segmenter_models``), made here when None."""
    from tracker.evidence import segmenter as seg
    from tracker.track.autostart import auto_start

    if not seg.available():
        raise TrackingError(
            "track: no initial pose given (--init TRC or --init-q q.csv), and the automatic start "
            f"needs the person segmenter: {seg.INSTALL_HINT}"
        )
    count = min(int(options.start_frames), n_frames)
    step = max(1, min(5, n_frames // max(count, 1)))  # 5: varied postures, read by decoding
    indices = list(range(0, min(n_frames, step * count), step))[:count]
    near = None if options.subject_near is None else np.array(options.subject_near)
    models = models or segmenter_models(options, rig.names)
    from tracker.evidence.segmenter import ModelPool

    with (
        open_take(take_dir, cameras=options.cameras) as full,  # the detector: full resolution
        ThreadPoolExecutor(options.workers) as pool,
    ):
        start = auto_start(
            body or Body.from_urdf(),
            rig,
            _read_ahead(full.frames, indices),
            ModelPool(models[0]),
            scale=options.scale,
            near=near,
            landmarks=options.landmarks,
            trackers=models[1],
            pool=pool if options.workers > 1 else None,
        )
    poses = (np.array(start.frames), start.qs) if start.qs is not None and len(start.qs) > 1 else None
    return start.body, start.q, poses


def _read_ahead(frames: TakeFrames, indices: list[int]):
    """(index, images) of ``indices`` in order, the next one decoded in a thread meanwhile."""
    with ThreadPoolExecutor(1) as pool:
        pending = pool.submit(frames.read, indices[0]) if indices else None
        for k, i in enumerate(indices):
            images = pending.result()
            pending = pool.submit(frames.read, indices[k + 1]) if k + 1 < len(indices) else None
            yield i, images


def _track(
    take,
    rig,
    body,
    q0,
    out_dir,
    options,
    n_total,
    done,
    progress,
    take_dir,
    rate,
    source="temporal",
    image_scale=1.0,
    segmenters=None,
) -> dict:
    tracker = Tracker(body, rig, q0, tracker_options_for(options.tracker, source))
    if source == "segmenter":
        from tracker.evidence.segmented import SegmenterEvidence

        models, trackers = segmenters or segmenter_models(options, rig.names)
        builder = SegmenterEvidence(models, options.evidence, workers=options.workers, trackers=trackers)
    else:
        builder = EvidenceBuilder.from_take(
            take, options.evidence, workers=options.workers, use_masks=source == "masks"
        )
    use_masks = source == "masks"
    reader = FramePrefetcher(take, use_masks=use_masks)
    ahead = None  # made inside the try below: if it cannot start, the finally closes the rest
    # masks / background: the regions always come from the two-frame rule of EvidenceAhead,
    # built beside the fit (a thread or a process) or, off, when the frame asks: the same
    # results either way. The segmenter's detections ahead are an option (they change results).
    look_ahead_on = source != "segmenter" or bool(options.look_ahead)
    backup = out_dir / ".resume"
    writer = ResultWriter(out_dir, body.joint_names, body.keypoint_names, rate)
    start = 0
    wall0 = time.perf_counter()
    warned: set[str] = set()
    detections = _detection_writer(out_dir, done, n_total) if source == "segmenter" else None
    accepted: dict = {}

    def look_ahead(j: int) -> None:
        """Frame j's segmenter detections (``SegmenterEvidence.lookahead``) or evidence
        (``EvidenceAhead``), started now around the prediction two frames ahead."""
        q2 = tracker.predict(steps=2)

        def images():
            frame_images, _, bad = reader.peek(j)
            return {n: im for n, im in frame_images.items() if n not in bad}

        def inputs():
            frame_images, masks, bad = reader.peek(j)
            good = {n: im for n, im in frame_images.items() if n not in bad}
            return good, masks and {n: m for n, m in masks.items() if n not in bad}

        if ahead is not None:
            ahead.start(j, inputs, tracker.predicted_boxes(q2))
        else:
            builder.lookahead(j, images, tracker.predicted_boxes(q2), _predicted_keypoints(tracker, rig, q2))

    try:
        if source != "segmenter":
            threaded = options.workers > 1 and options.look_ahead is not False
            ahead = EvidenceAhead(builder, threaded=threaded, process=options.evidence_process)
        if done is not None:
            frames_done, qs, rows = done
            start = min(len(frames_done), n_total)
            for i in range(start):
                writer.write(int(frames_done[i]), qs[i], body.keypoints(qs[i]), row_values(rows[i]))
            if look_ahead_on and 0 < start < n_total:
                # the look-ahead detections of frame `start`, as the unbroken run made them
                # at frame start - 1 (from the state after start - 2): --resume stays exact
                tracker.restore(qs[: start - 1], writer.records[: start - 1])
                if not tracker.coasting:
                    look_ahead(start)
                tracker.restore(qs[start - 1 : start], writer.records[start - 1 : start])
            else:
                tracker.restore(qs[:start], writer.records[:start])
            if backup.is_dir():
                shutil.rmtree(backup)
        problems: dict[str, str] = {}
        empty: list[str] = []

        def evidence_fn(i, boxes):
            images, masks, bad = reader.get(i, next_index=i + 1 if i + 1 < n_total else None)
            problems.clear()
            problems.update(bad)
            good = {n: im for n, im in images.items() if n not in bad}
            kept_masks = masks and {n: m for n, m in masks.items() if n not in bad}
            if source == "segmenter":
                predicted = _predicted_keypoints(tracker, rig, tracker.predict()) if boxes else None
                evidence = builder.frame(good, boxes, predicted, index=i)
                if look_ahead_on and boxes and i + 1 < n_total:
                    look_ahead(i + 1)  # runs beside this frame's fit
            elif ahead is not None:  # the look-ahead's evidence where it holds the boxes
                evidence = ahead.frame(i, good, boxes, kept_masks)
                if boxes and i + 1 < n_total:
                    look_ahead(i + 1)  # built beside this frame's fit
            else:  # tracking.EvidenceFn: boxes None = no prediction, every camera's whole image
                evidence = builder.frame(good, boxes, kept_masks, skip_unboxed=True)
            for name in bad:
                if name not in warned:
                    warned.add(name)
                    warnings.warn(
                        f"camera {name!r}: frame {i} unreadable, tracked without that view ({bad[name]}); "
                        "later drops of this camera are flagged in frames.csv only",
                        stacklevel=2,
                    )
                evidence[name] = Evidence.none(
                    name, rig[name].size, Roi(0, 0, 0, 0), f"unreadable: {bad[name]}"
                )
            # views where the person was predicted but no silhouette was found (gone black,
            # noise, the person left that view): a note per camera
            empty.clear()
            empty.extend(
                n for n, e in evidence.items() if n not in bad and e.empty and _silhouette_fault(e.reason)
            )
            accepted.clear()
            accepted.update(
                {n: e.keypoints for n, e in evidence.items() if not e.empty and e.keypoints is not None}
            )
            return evidence

        for i in range(start, n_total):
            outcome = tracker.step(i, evidence_fn)
            notes = tuple(f"dropped:{name}" for name in rig.names if name in problems)
            notes += tuple(f"empty:{name}" for name in rig.names if name in empty)
            if notes:
                outcome = replace(outcome, flags=outcome.flags + notes)
            writer.write(outcome.frame, outcome.q, outcome.keypoints, outcome.diagnostics())
            if detections is not None:
                for name in rig.names:
                    if name in accepted:
                        kp = accepted[name].scaled(1.0 / image_scale)
                        detections.write(outcome.frame, name, kp.pixels, kp.confidence)
            if progress is not None:
                progress(outcome, n_total)
            if (i + 1) % SUMMARY_EVERY == 0:
                writer.write_summary(_summary(writer, time.perf_counter() - wall0, take_dir, rig, start))
        summary = _summary(writer, time.perf_counter() - wall0, take_dir, rig, start)
        writer.write_summary(summary)
    finally:
        if ahead is not None:
            ahead.close()
        reader.close()
        writer.close()
        builder.close()
        if detections is not None:
            detections.close()
    return summary


def _detection_writer(out_dir: Path, done, n_total: int):
    """keypoints2d.csv's writer; on resume, the rows of the frames kept are written again."""
    from tracker.io.detections import FILENAME, DetectionWriter, read_detections

    kept = {}
    if done is not None and (out_dir / FILENAME).is_file():
        start = min(len(done[0]), n_total)
        kept = {k: v for k, v in read_detections(out_dir / FILENAME).items() if k[0] < start}
    writer = DetectionWriter(out_dir)
    for (frame, camera), (pixels, conf) in sorted(kept.items()):
        writer.write(frame, camera, pixels, conf)
    return writer


def _silhouette_fault(reason: str) -> bool:
    """True for a view without evidence because of its image (not its predicted box)."""
    return reason.startswith(("silhouette", "blank"))


#: summary.json is rewritten every this many frames (and at the end).
SUMMARY_EVERY = 50


def _summary(writer: ResultWriter, wall_s: float, take_dir, rig: Rig, start: int) -> dict:
    records = writer.records
    summary = summarise(records[start:], wall_s)  # timings and fps: this session's frames
    totals = summarise(records)
    for key in ("frames", "flagged_frames", "flags", "flag_counts", "median_iterations",
                "mean_iterations", "rms_px_mean", "rms_px_median"):  # fmt: skip
        summary[key] = totals[key]
    summary.update({"take": str(take_dir), "cameras": list(rig.names), "resumed_from": start})
    return summary


def _check_resume(out_dir: Path, options: RunOptions) -> None:
    if not (out_dir / "body.urdf").is_file():
        raise TrackingError(f"{out_dir}: cannot resume, body.urdf is missing from the result folder")
    meta = out_dir / "run.json"
    if meta.is_file():
        record = json.loads(meta.read_text())
        saved = record.get("options", {})
        now = options_dict(options)
        # who builds the evidence changes no result: the workers, and with masks or background
        # subtraction the look-ahead (tracker.evidence.lookahead), in a thread or a process
        same = {"workers", "evidence_process"}
        if record.get("silhouettes") not in (None, "segmenter"):
            same.add("look_ahead")
        diff = sorted(k for k in _diff_keys(saved, now) if k not in same)
        if diff:
            warnings.warn(
                f"{out_dir}: resuming with options that differ from the interrupted run's "
                f"({', '.join(diff)}): the result will differ from an unbroken run",
                stacklevel=3,
            )


def _diff_keys(a, b, prefix=""):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in set(a) | set(b):
            yield from _diff_keys(a.get(k), b.get(k), f"{prefix}{k}.")
    elif a != b:
        yield prefix.rstrip(".")


class FramePrefetcher:
    """Reads frame i + 1 (images and masks, PNG or video decoding) in a background thread
    while frame i is being tracked: decoding releases the GIL, so it overlaps the fit.

    Frames are read tolerantly (``TakeFrames.read_available``): ``get`` returns the images,
    the masks (or None) and, per camera whose frame or mask is unreadable, the reason.
    """

    def __init__(self, take: TakeFrames, use_masks: bool = True):
        self.take = take
        self.use_masks = use_masks and any(take.has_masks(n) for n in take.cameras)
        self._pool = ThreadPoolExecutor(1)
        self._pending: dict[int, Future] = {}
        self._got = -1  # the last frame ``get`` returned
        self._lock = threading.Lock()  # peek may run in a look-ahead thread

    def _read(self, i: int):
        return self.take.read_available(i, masks=self.use_masks)

    def peek(self, i: int):
        """(images, masks or None, problems) of frame i, which stays to be ``get``; it is read
        now unless it is being read already (a frame ``get`` has returned already is read
        again, and not kept)."""
        with self._lock:
            future = self._pending.get(i)
            if future is None:  # every read in the one reading thread: decoders are not thread-safe
                future = self._pool.submit(self._read, i)
                if i > self._got:
                    self._pending[i] = future
        result = future.result()
        return result.images, result.masks, result.problems

    def get(self, i: int, next_index: int | None = None):
        """(images, masks or None, problems) of frame i; starts reading ``next_index``."""
        with self._lock:
            future = self._pending.pop(i, None) or self._pool.submit(self._read, i)
            self._got = max(self._got, i)
            if next_index is not None and next_index not in self._pending:
                self._pending[next_index] = self._pool.submit(self._read, next_index)
        result = future.result()
        return result.images, result.masks, result.problems

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def calibration_start(take_dir, options: RunOptions, *, init_trc=None, init_q=None, urdf=None):
    """(body, q0, silhouette source) of a take as ``track_take`` finds them before it
    calibrates (``tracker calibrate``): IK of the init TRC (scaled unless ``options.scale`` is
    False), the first row of a q.csv, or the automatic start (extra ``video``)."""
    take_dir = Path(take_dir)
    body = Body.from_urdf(urdf)
    with open_take(take_dir, options.image_scale, cameras=options.cameras) as opened:
        rig, n = opened.take.rig, opened.take.n_frames
        video = (take_dir / "videos").is_dir()
        source = silhouette_source(opened.frames, options.silhouettes, video, options.use_masks)
    if init_trc is not None:
        body, q0 = initial_pose_from_trc(body, Path(init_trc), scale=options.scale)
    elif init_q is not None:
        _, qs, _ = read_q_csv(init_q)
        if qs.shape[0] == 0 or qs.shape[1] != body.nq:
            raise TrackingError(f"{init_q}: needs rows of {body.nq} q values, got shape {qs.shape}")
        q0 = qs[0]
    else:
        body, q0, _ = _auto_start(take_dir, rig, body, options, n)
    return body, q0, source
