"""Calibrate the subject's shape on a take folder (``tracker calibrate``, and ``tracker track``'s
automatic calibration).

The poses of the candidate frames come from the init TRC when it covers them (IK of each frame
on the start body), else from a short track of the take's first frames with the start body.
Among them ``CalibrationOptions.frames`` frames of varied postures are kept
(``tracker.calibrate.choose_frames``, frame 0 always), their evidence is built as the run
builds it (same silhouette source, same processing scale), and ``tracker.calibrate.calibrate``
fits the shape and their poses.
"""

from __future__ import annotations

import tempfile
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

from tracker.body import Body
from tracker.calibrate import CalibrationOptions, CalibrationResult, calibrate, choose_frames
from tracker.errors import TrackingError
from tracker.shape import ShapeSpace

#: Candidate frames: the first this many frames of the take (every ``CANDIDATE_STEP``-th).
CANDIDATE_SPAN = 60
CANDIDATE_STEP = 2


class TakeCalibration(NamedTuple):
    """A take's calibration.

    Attributes:
        result: the solver's result (``result.body`` is the calibrated body).
        frames: (F,) take frame indices used.
        q0: (nq,) the calibrated pose of frame 0 (the start of a track).
        report: what was fitted, for run.json (``report_of``).
    """

    result: CalibrationResult
    frames: np.ndarray
    q0: np.ndarray
    report: dict


def _trc_poses(body: Body, trc_path: Path, indices: np.ndarray) -> np.ndarray | None:
    from tracker.ik.subject import fit_sequence
    from tracker.io.trc import read_trc

    trc = read_trc(trc_path)
    indices = indices[indices < trc.points.shape[0]]
    if len(indices) < 2:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the start already warned about missing markers
        _, qs, _ = fit_sequence(body, trc, scale=False, frames=list(indices), restart=None)
    return qs


def _tracked_poses(take_dir: Path, body: Body, q0: np.ndarray, options, span: int) -> np.ndarray:
    """q of the take's first ``span`` frames tracked from q0 with ``body`` (no calibration)."""
    from dataclasses import replace

    from tracker.io.qcsv import q_names, read_q_csv, write_q_csv
    from tracker.run import track_take

    with tempfile.TemporaryDirectory(prefix="tracker-calibrate-") as tmp:
        tmp = Path(tmp)
        (tmp / "body.urdf").write_text(body.description.xml)
        write_q_csv(tmp / "q0.csv", q0[None], q_names(body.joint_names))
        opts = replace(options, calibrate="off", scale=False)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            track_take(take_dir, tmp / "run", init_q=tmp / "q0.csv", body=body, options=opts, frames=span)
        _, qs, _ = read_q_csv(tmp / "run" / "q.csv")
    return qs


def frame_evidence(take_dir: Path, indices, options) -> tuple[list[list], object]:
    """Per frame index, the evidence of every camera (rig order), built as a run with
    ``options`` (a ``RunOptions``) builds it; and the rig at the processing scale."""
    from tracker.evidence.builder import EvidenceBuilder
    from tracker.io.take import open_take
    from tracker.run import silhouette_source

    with open_take(take_dir, options.image_scale) as opened:
        frames, rig = opened.frames, opened.rig
        video = (Path(take_dir) / "videos").is_dir()
        source = silhouette_source(frames, options.silhouettes, video, options.use_masks)
        if source == "segmenter":
            from tracker.evidence.segmented import SegmenterEvidence
            from tracker.segmenter import MediaPipeSegmenter

            builder = SegmenterEvidence(MediaPipeSegmenter(), options.evidence)
        else:
            builder = EvidenceBuilder.from_take(frames, options.evidence, use_masks=source == "masks")
        out = []
        try:
            for i in indices:
                got = frames.read_available(int(i), masks=source == "masks")
                images = {n: im for n, im in got.images.items() if im is not None}
                if source == "segmenter":
                    ev = builder.frame(images, None, None)
                else:
                    ev = builder.frame(images, None, got.masks)
                out.append([ev.get(n) for n in rig.names])
        finally:
            builder.close()
    return out, rig


def report_of(space: ShapeSpace, result: CalibrationResult, frames: np.ndarray) -> dict:
    """run.json's ``calibration`` entry: the fitted radii and lengths against the default
    body's, the silhouette disagreement before / after, the frames and the time."""
    rep = space.describe(result.x)
    rep.update(
        {
            "frames": [int(f) for f in frames],
            "disagreement_before": [round(float(v), 4) for v in result.disagreement_before],
            "disagreement_after": [round(float(v), 4) for v in result.disagreement_after],
            "iterations": result.iterations,
            "cost_before": result.costs[0],
            "cost_after": result.cost,
            "seconds": round(result.seconds, 2),
        }
    )
    return rep


def calibrate_take(
    take_dir,
    body: Body,
    q0: np.ndarray,
    options=None,
    *,
    init_trc=None,
    frames=None,
    calibration: CalibrationOptions | None = None,
) -> TakeCalibration:
    """Fit the subject's shape (radii and lengths) on a take.

    Args:
        take_dir: the take folder.
        body: the start body (default or IK-scaled); the prior pulls toward it.
        q0: (nq,) its pose at frame 0.
        options: the run's ``RunOptions`` (silhouette source, evidence, image scale).
        init_trc: a TRC covering the take: the candidate frames' poses by IK (else tracked).
        frames: take frame indices to use (default: chosen among the candidates).
        calibration: the solver's settings.

    Raises:
        TrackingError: frame indices outside the take.
    """
    from tracker.io.take import open_take
    from tracker.run import RunOptions

    options = options or RunOptions()
    co = calibration or CalibrationOptions()
    take_dir = Path(take_dir)
    with open_take(take_dir) as opened:
        n = opened.take.n_frames
    if frames is not None:
        frames = np.array(sorted(set(int(f) for f in frames)), int)
        if len(frames) == 0 or frames.min() < 0 or frames.max() >= n:
            raise TrackingError(f"calibrate: frames must lie in 0..{n - 1}, got {list(frames)}")
        candidates = frames
    else:
        candidates = np.arange(0, min(n, CANDIDATE_SPAN), CANDIDATE_STEP)
    qs = _trc_poses(body, Path(init_trc), candidates) if init_trc is not None else None
    if qs is None or len(qs) != len(candidates):
        tracked = _tracked_poses(take_dir, body, q0, options, int(candidates.max()) + 1)
        qs = tracked[candidates]
    pick = np.arange(len(candidates)) if frames is not None else choose_frames(qs, co.frames)
    chosen = candidates[pick]
    evidence, rig = frame_evidence(take_dir, chosen, options)
    result = calibrate(body, rig, evidence, qs[pick], co)
    space = ShapeSpace(body)
    q_start = result.qs[0] if chosen[0] == 0 else q0
    return TakeCalibration(result, chosen, q_start, report_of(space, result, chosen))


def start_of(take_dir, options=None, *, init_trc=None, init_q=None, urdf=None) -> tuple[Body, np.ndarray]:
    """The start body and frame 0's pose of a take, as ``tracker track`` finds them: IK of the
    init TRC (scaled unless ``options.scale`` is False), the first row of a q.csv, or the
    automatic start (detected keypoints, extra ``video``)."""
    from tracker.ik.start import initial_pose_from_trc
    from tracker.io.qcsv import read_q_csv
    from tracker.io.take import open_take
    from tracker.run import RunOptions, _auto_start

    options = options or RunOptions()
    body = Body.from_urdf(urdf)
    if init_trc is not None:
        return initial_pose_from_trc(body, Path(init_trc), scale=options.scale)
    if init_q is not None:
        _, qs, _ = read_q_csv(init_q)
        if qs.shape[0] == 0 or qs.shape[1] != body.nq:
            raise TrackingError(f"{init_q}: needs rows of {body.nq} q values, got shape {qs.shape}")
        return body, qs[0]
    with open_take(take_dir) as opened:
        rig, n = opened.take.rig, opened.take.n_frames
    return _auto_start(Path(take_dir), rig, body, options, n)
