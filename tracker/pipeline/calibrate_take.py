"""Calibrate the subject's shape on a take folder (``tracker calibrate``, and ``tracker track``'s
automatic calibration).

The poses of the candidate frames come from the init TRC when it covers them (IK of each frame
on the start body), else from a short track of the take's first frames with the start body.
Among them ``CalibrationOptions.frames`` frames of varied postures are kept
(``tracker.fit.shape_fit.choose_frames``, frame 0 always), their evidence is built as the run
builds it (same silhouette source, same processing scale), and ``tracker.fit.shape_fit.calibrate``
fits the shape and their poses.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

from tracker.body.body import Body
from tracker.body.shape import ShapeSpace
from tracker.errors import TrackingError
from tracker.fit.shape_fit import CalibrationOptions, CalibrationResult, calibrate, choose_frames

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
        adopted: the shape's gain reaches ``MIN_SHAPE_GAIN``: a run with ``calibrate="auto"``
            tracks with ``result.body``; else with the start body, as if not calibrated.
    """

    result: CalibrationResult
    frames: np.ndarray
    q0: np.ndarray
    report: dict
    adopted: bool


def _trc_poses(body: Body, trc_path: Path, indices: np.ndarray, up: str = "auto") -> np.ndarray | None:
    from tracker.ik.subject import fit_sequence
    from tracker.io.trc import read_trc

    with warnings.catch_warnings():
        # the start already warned about missing markers and the file's axes
        warnings.simplefilter("ignore")
        trc = read_trc(trc_path, up=up)
        indices = indices[indices < trc.points.shape[0]]
        if len(indices) < 2:
            return None
        try:
            _, qs, _ = fit_sequence(body, trc, scale=False, frames=list(indices), restart=None)
        except TrackingError as exc:  # it names the frame: say which file
            raise TrackingError(f"{trc_path}: the calibration's frames: {exc}") from None
    return qs


class _Source:
    """A take opened at the run's processing scale, with the run's silhouette source."""

    def __init__(self, take_dir: Path, options, source: str, segmenters=None):
        from tracker.evidence.builder import EvidenceBuilder
        from tracker.io.take import open_take

        with warnings.catch_warnings():  # the run's (or the command's) own open said them
            warnings.simplefilter("ignore")
            self.opened = open_take(
                take_dir, options.image_scale, cameras=options.cameras, camera_map=options.camera_map
            )
        self.frames, self.rig, self.source = self.opened.frames, self.opened.rig, source
        from tracker.io.prefetch import FramePrefetcher

        # the next frame asked for is decoded (each camera in its thread) while this one's
        # evidence is built
        self.reader = FramePrefetcher(
            self.frames, use_masks=source == "masks", depth=1, threads=options.workers
        )
        self._own = None
        if source == "segmenter":
            from tracker.evidence.segmented import SegmenterEvidence
            from tracker.track.segmenter_loop import segmenter_models

            if segmenters is None:  # made here: closed here
                segmenters = self._own = segmenter_models(options, self.rig.names)
            models, trackers = segmenters
            self.builder = SegmenterEvidence(
                models, options.evidence, workers=options.workers, trackers=trackers
            )
        else:
            self.builder = EvidenceBuilder.from_take(
                self.frames, options.evidence, workers=options.workers, use_masks=source == "masks"
            )

    def evidence(self, i: int, boxes=None, predicted=None, next_index: int | None = None) -> dict:
        """Evidence per camera name of frame i (the frame loop's ``EvidenceFn``); with the
        segmenter, ``predicted`` (per camera, the predicted keypoints) is its check that the
        person found is the subject, as in the run. ``next_index``: the frame asked for next,
        decoded meanwhile."""
        images, masks, _ = self.reader.get(int(i), next_index)
        images = {n: im for n, im in images.items() if im is not None}
        if self.source == "segmenter":
            return self.builder.frame(images, boxes, predicted)
        return self.builder.frame(images, boxes, masks, skip_unboxed=boxes is not None)

    def evidence_at(self, i: int, tracker, q: np.ndarray, next_index: int | None = None) -> dict:
        """Evidence of frame i for a known pose q of it: with the segmenter, around the boxes
        of the body at q with its keypoints as the subject check (the whole image would be
        searched for anyone, the bystander too); the whole images otherwise."""
        if self.source != "segmenter":
            return self.evidence(i, next_index=next_index)
        from tracker.track.segmenter_loop import predicted_keypoints

        boxes, predicted = tracker.predicted_boxes(q), predicted_keypoints(tracker, self.rig, q)
        return self.evidence(i, boxes, predicted, next_index)

    def close(self) -> None:
        from tracker.track.segmenter_loop import close_segmenter_models

        self.reader.close()
        self.builder.close()
        close_segmenter_models(self._own)
        self.opened.close()


def _tracker(src: _Source, body: Body, q0: np.ndarray, options):
    """The run's frame loop (``tracker.pipeline.frame_loop.run_frames``): its settings for the silhouette source."""
    from tracker.track.segmenter_loop import tracker_options_for
    from tracker.track.tracker import Tracker

    return Tracker(body, src.rig, q0, tracker_options_for(options.tracker, src.source))


def _tracked_outcomes(src: _Source, body: Body, q0: np.ndarray, options, span: int) -> list:
    """FrameOutcome of the take's first ``span`` frames tracked from q0 with ``body`` (no
    calibration), as the run tracks them: the source's relaxed checks, the keypoint term and,
    with the segmenter, the predicted keypoints as its subject check (without them the track
    of the Pose2Sim demo left the subject at frame 50: docs/results.md)."""
    from tracker.track.segmenter_loop import predicted_keypoints

    tracker = _tracker(src, body, q0, options)

    def evidence_fn(i, boxes):
        predicted = None
        if src.source == "segmenter" and boxes:
            predicted = predicted_keypoints(tracker, src.rig, tracker.predict())
        return src.evidence(i, boxes, predicted, i + 1 if i + 1 < span else None)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [tracker.step(i, evidence_fn) for i in range(span)]


#: A tracked candidate frame whose silhouette disagreement is above this (fraction of the
#: observed area) is not used: the pose is wrong there, and the calibration would fit the
#: shape to the mistake (a right fit on the segmenter's masks is at 0.10-0.20).
MAX_CANDIDATE_DISAGREEMENT = 0.35


def _usable(outcome) -> bool:
    """A tracked frame trusted as a calibration start: fitted, not diverged, silhouettes agree."""
    from tracker.track.tracker import DIVERGENCE_FLAGS

    if outcome.fit is None or any(f in DIVERGENCE_FLAGS for f in outcome.flags):
        return False
    return outcome.disagreement is None or outcome.disagreement <= MAX_CANDIDATE_DISAGREEMENT


def frame_evidence(take_dir, indices, options, source: str) -> tuple[list[list], object]:
    """Per frame index, the evidence of every camera (rig order), built as a run with
    ``options`` (a ``RunOptions``) and silhouette ``source`` builds it; and the rig at the
    processing scale."""
    src = _Source(Path(take_dir), options, source)
    try:
        indices = [int(i) for i in indices]
        nexts = [*indices[1:], None]
        return [
            [src.evidence(i, next_index=j).get(n) for n in src.rig.names]
            for i, j in zip(indices, nexts, strict=True)
        ], src.rig
    finally:
        src.close()


#: The calibrated body is adopted (``RunOptions.calibrate="auto"``) when its shape removes at
#: least this share of the cost the start body leaves with its poses fitted alone. Measured
#: (docs/results.md): our own renders, where the start body is the true one, 0.2-1.5%, and 8.7%
#: on a dance whose small hands change (adopting it there changes its MPJPE by 0.01 mm); the
#: real Pose2Sim take 15%; realistic meshes 35-45%.
MIN_SHAPE_GAIN = 0.1

#: A factor whose posterior std is below this fraction of the prior's alone is determined by the
#: images (its variance cut by 4 or more); the others are held by the prior.
DETERMINED_RATIO = 0.5


def shape_gain(result: CalibrationResult) -> float:
    """The fitted shape's share of the cost it removes against the base body with its poses
    fitted alone (``CalibrationResult.cost_base``): 0 when the shape changes nothing."""
    return float(1.0 - result.cost / result.cost_base) if result.cost_base > 0 else 0.0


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
            "cost_base": result.cost_base,
            "cost_after": result.cost,
            "gain": round(shape_gain(result), 4),
            "posterior_std": {n: round(float(v), 4) for n, v in zip(space.names, result.std, strict=True)},
            "determined": [
                n for n, r in zip(space.names, result.prior_ratio, strict=True) if r < DETERMINED_RATIO
            ],
            "seconds": round(result.seconds, 2),
        }
    )
    return rep


def calibrate_take(
    take_dir,
    body: Body,
    q0: np.ndarray,
    options,
    source: str,
    *,
    init_trc=None,
    frames=None,
    calibration: CalibrationOptions | None = None,
    segmenters=None,
    start_poses: tuple[np.ndarray, np.ndarray] | None = None,
) -> TakeCalibration:
    """Fit the subject's shape (radii and lengths) on a take.

    Args:
        take_dir: the take folder, or the run's ``OpenTake`` (its frames are read again by a
            decoder of the calibration's own, so that the run's are read in order from frame 0).
        body: the start body (default or IK-scaled); the prior pulls toward it.
        q0: (nq,) its pose at frame 0.
        options: the run's ``RunOptions`` (evidence, image scale, frame loop settings).
        source: the run's silhouette source (``tracker.pipeline.track_take.silhouette_source``).
        init_trc: a TRC covering the take: the candidate frames' poses by IK (else tracked).
        frames: take frame indices to use (default: chosen among the candidates).
        calibration: the solver's settings (default: ``CalibrationOptions()``, without the
            lengths when ``init_trc`` scaled them, ``options.scale``; with the tapers when
            ``options.calibrate_taper``, the shifts when ``options.calibrate_shifts``, and the
            run's ``silhouette_weight``).
        segmenters: the run's segmenter models (``segmenter_models``), made here when None.
        start_poses: (frame indices, (N, nq) configurations) of the automatic start's frames
            (``AutoStart.qs``: fitted to their triangulated keypoints): the candidates, in
            place of the short track (which then does not run).

    Raises:
        TrackingError: frame indices outside the take.
    """
    from tracker.io.take import OpenTake, open_take

    t0 = time.perf_counter()
    # lengths scaled by IK from a TRC's 3-D keypoints are better than what the outlines give
    # (on a body not made of cones they absorb the shape mismatch: docs/results.md)
    co = calibration or CalibrationOptions(
        lengths=not (init_trc is not None and options.scale),
        taper=bool(getattr(options, "calibrate_taper", False)),
        shifts=bool(getattr(options, "calibrate_shifts", False)),
    )
    if calibration is None:  # the run's image->model silhouette term, in calibration too
        from dataclasses import replace

        weight = options.tracker.solver.silhouette_weight
        co = replace(co, solver=replace(co.solver, silhouette_weight=weight))
    if isinstance(take_dir, OpenTake):  # the run's opened take: its description, no second open
        n, take_dir = take_dir.take.n_frames, take_dir.take.path
    else:
        take_dir = Path(take_dir)
        with open_take(take_dir, camera_map=getattr(options, "camera_map", None)) as opened:
            n = opened.take.n_frames
    if frames is not None:
        frames = np.array(sorted(set(int(f) for f in frames)), int)
        if len(frames) == 0 or frames.min() < 0 or frames.max() >= n:
            raise TrackingError(f"calibrate: frames must lie in 0..{n - 1}, got {list(frames)}")
        candidates = frames
    elif start_poses is not None and init_trc is None:
        candidates = np.asarray(start_poses[0], int)
    else:
        candidates = np.arange(0, min(n, CANDIDATE_SPAN), CANDIDATE_STEP)
    qs = _trc_poses(body, Path(init_trc), candidates, options.init_up) if init_trc is not None else None
    if qs is None and frames is None and start_poses is not None:
        qs = np.asarray(start_poses[1], float)
    src = _Source(take_dir, options, source, segmenters)
    try:
        if qs is None or len(qs) != len(candidates):
            outcomes = _tracked_outcomes(src, body, q0, options, int(candidates.max()) + 1)
            # frame 0 is kept whatever its flags: it is the start of the run (choose_frames)
            keep = np.array([i == 0 or _usable(outcomes[i]) for i in candidates])
            if frames is None and keep.sum() >= 2:
                candidates = candidates[keep]
            qs = np.array([outcomes[i].q for i in candidates])
        pick = np.arange(len(candidates)) if frames is not None else choose_frames(qs, co.frames)
        chosen = candidates[pick]
        tracker = _tracker(src, body, q0, options)
        nexts = [*(int(i) for i in chosen[1:]), None]
        evidence = [
            [ev.get(n) for n in src.rig.names]
            for ev in (
                src.evidence_at(int(i), tracker, q, j)
                for i, q, j in zip(chosen, qs[pick], nexts, strict=True)
            )
        ]
        rig = src.rig
    finally:
        src.close()
    result = calibrate(body, rig, evidence, qs[pick], co)
    space = ShapeSpace(body, taper=co.taper, shifts=co.shifts)
    q_start = result.qs[0] if chosen[0] == 0 else q0
    report = report_of(space, result, chosen)
    report["seconds_total"] = round(time.perf_counter() - t0, 2)  # with the short track, evidence
    adopted = shape_gain(result) >= MIN_SHAPE_GAIN
    report["adopted"] = adopted
    report["min_gain"] = MIN_SHAPE_GAIN
    return TakeCalibration(result, chosen, q_start, report, adopted)
