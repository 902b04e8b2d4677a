"""Track a whole take folder into a result folder (what ``tracker track`` runs).

The result folder also keeps ``body.urdf`` (the subject-scaled body the run used) and
``calibration.toml``, so that a result can be viewed, exported or resumed on its own.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tracker.body import Body
from tracker.camera import Rig
from tracker.errors import FormatError, TrackingError
from tracker.evidence.builder import EvidenceBuilder, EvidenceOptions
from tracker.evidence.frames import TakeFrames
from tracker.io.results import ResultWriter, read_q_csv, read_results
from tracker.io.trc import read_trc
from tracker.tracking import FrameOutcome, Tracker, TrackerOptions, summarise


@dataclass(frozen=True)
class RunOptions:
    """Settings of a tracking run.

    Attributes:
        tracker: frame loop and solver settings.
        evidence: image evidence settings.
        scale: scale the body's segments to the subject from the init TRC (IK) first.
        workers: threads building the cameras' evidence in parallel.
        use_masks: use the take's masks/ when present; False: background subtraction always.
    """

    tracker: TrackerOptions = field(default_factory=TrackerOptions)
    evidence: EvidenceOptions = field(default_factory=EvidenceOptions)
    scale: bool = True
    workers: int = 1
    use_masks: bool = True


def load_rig(take_dir: Path) -> Rig:
    """The take's calibration (``calibration.toml``)."""
    path = Path(take_dir) / "calibration.toml"
    if not path.is_file():
        raise FormatError(f"{take_dir}: no calibration.toml in the take folder")
    return Rig.load(path)


def initial_pose_from_trc(
    body: Body, trc_path: Path, scale: bool = True, frame: int = 0
) -> tuple[Body, np.ndarray]:
    """Body (scaled to the subject when ``scale``) and its q fitted to one TRC frame.

    Markers that are not body keypoints are ignored; body keypoints missing from the file
    are named in a warning and the fit uses the others.
    """
    from tracker.ik import fit_keypoints, fit_subject

    trc = read_trc(trc_path)
    if not 0 <= frame < trc.points.shape[0]:
        raise TrackingError(f"{trc_path}: has {trc.points.shape[0]} frames, frame {frame} asked")
    known = set(body.keypoint_names)
    missing = [n for n in body.keypoint_names if n not in trc.names]
    if missing:
        warnings.warn(
            f"{trc_path}: markers missing, fitting without them: {', '.join(missing)}", stacklevel=2
        )
    if not known & set(trc.names):
        raise TrackingError(
            f"{trc_path}: none of the body's keypoints ({', '.join(body.keypoint_names)}) is in the file"
        )
    if scale:
        body = fit_subject(body, trc)
    targets = {n: p for n, p in trc.frame(frame).items() if n in known}
    result = fit_keypoints(body, targets, warn=False)
    return body, result.q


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

    Args:
        take_dir: the take folder (docs/formats.md).
        out_dir: the result folder (created).
        init_trc: TRC whose first frame initialises the pose (IK), and scales the body.
        init_q: q.csv whose first row is the initial configuration (of ``body``).
        body: the body (default: the shipped model; with init_trc and scaling, its scaled copy).
        options: run settings.
        frames: track only the first ``frames`` frames.
        resume: continue an interrupted run in ``out_dir`` from its last complete frame.
        progress: called after every frame with (outcome, total frames).

    Returns:
        the run's summary (also written to summary.json).
    """
    options = options or RunOptions()
    take_dir, out_dir = Path(take_dir), Path(out_dir)
    rig = load_rig(take_dir)
    take = TakeFrames(take_dir, {cam.name: cam.size for cam in rig.cameras})
    n_total = len(take) if frames is None else min(int(frames), len(take))
    done = None
    if resume and (out_dir / "q.csv").is_file():
        done = read_results(out_dir)
        body = Body.from_urdf(out_dir / "body.urdf")
        q0 = done.q[0]
    else:
        body = body or Body.from_urdf()
        if init_trc is not None:
            body, q0 = initial_pose_from_trc(body, Path(init_trc), scale=options.scale)
        elif init_q is not None:
            _, qs, _ = read_q_csv(init_q)
            if qs.shape[0] == 0 or qs.shape[1] != body.nq:
                raise TrackingError(f"{init_q}: needs rows of {body.nq} q values, got shape {qs.shape}")
            q0 = qs[0]
        else:
            raise TrackingError("track: give an initial pose (init_trc or init_q)")
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "body.urdf").write_text(body.description.xml)
    rig.save(out_dir / "calibration.toml")
    tracker = Tracker(body, rig, q0, options.tracker)
    builder = EvidenceBuilder.from_take(
        take, options.evidence, workers=options.workers, use_masks=options.use_masks
    )
    outcomes: list[FrameOutcome] = []
    writer = ResultWriter(out_dir, body.joint_names, body.keypoint_names, _rate(take_dir))
    start = 0
    wall0 = time.perf_counter()
    try:
        if done is not None and len(done.frames):
            start = len(done.frames)
            for i in range(start):
                diag = done.diagnostics[i] if i < len(done.diagnostics) else {}
                writer.write(int(done.frames[i]), done.q[i], done.keypoints[i], diag)
            tracker.restore(done.q, done.diagnostics)

        reader = FramePrefetcher(take, use_masks=options.use_masks)

        def evidence_fn(i, boxes):
            images, masks = reader.get(i, next_index=i + 1 if i + 1 < n_total else None)
            return builder.frame(images, boxes, masks, skip_unboxed=True)

        def on_frame(outcome: FrameOutcome):
            writer.write(outcome.frame, outcome.q, outcome.keypoints, outcome.diagnostics())
            outcomes.append(outcome)
            if progress is not None:
                progress(outcome, n_total)

        tracker.run(range(start, n_total), evidence_fn, on_frame)
        summary = summarise(outcomes, time.perf_counter() - wall0)
        summary.update({"take": str(take_dir), "cameras": list(rig.names), "resumed_from": start})
        writer.write_summary(summary)
    finally:
        if "reader" in locals():
            reader.close()
        writer.close()
        builder.close()
        take.close()
    return summary


class FramePrefetcher:
    """Reads frame i + 1 (images and masks, PNG or video decoding) in a background thread
    while frame i is being tracked: decoding releases the GIL, so it overlaps the fit."""

    def __init__(self, take: TakeFrames, use_masks: bool = True):
        self.take = take
        self.use_masks = use_masks and any(take.has_masks(n) for n in take.cameras)
        self._pool = ThreadPoolExecutor(1)
        self._pending: dict[int, Future] = {}

    def _read(self, i: int):
        return self.take.read(i), (self.take.read_masks(i) if self.use_masks else None)

    def get(self, i: int, next_index: int | None = None):
        """(images, masks or None) of frame i; starts reading ``next_index``."""
        future = self._pending.pop(i, None)
        result = future.result() if future is not None else self._read(i)
        if next_index is not None and next_index not in self._pending:
            self._pending[next_index] = self._pool.submit(self._read, next_index)
        return result

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def _rate(take_dir: Path) -> float:
    import json

    meta = Path(take_dir) / "take.json"
    if meta.is_file():
        return float(json.loads(meta.read_text()).get("rate", 30.0))
    return 30.0
