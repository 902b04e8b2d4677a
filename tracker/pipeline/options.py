"""The settings of a tracking run (``RunOptions``) and the choice of its silhouette source.

``tracker.pipeline.track_take`` runs them; the CLI, the batch and the benches build them.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import asdict, dataclass, field

import numpy as np

from tracker.errors import OptionError, TrackingError
from tracker.evidence.evidence import EvidenceOptions
from tracker.io.frames import TakeFrames
from tracker.track.tracker import TrackerOptions

#: The evidence threads of a run at most: each view's evidence is independent, so more cores
#: build more views at once up to one per camera; with the segmenter each thread holds a model
#: of its own (about 100 MB).
MAX_WORKERS = 4


def default_workers() -> int:
    """The evidence threads of a run: the cores this process may run on (its CPU affinity: a
    cpuset limits it, a CPU quota does not), from 1 to ``MAX_WORKERS``."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, MAX_WORKERS))


@dataclass(frozen=True)
class RunOptions:
    """Settings of a tracking run.

    Attributes:
        tracker: frame loop and solver settings.
        evidence: image evidence settings.
        scale: scale the body's segments to the subject from the init TRC (IK) first.
        workers: threads building the cameras' evidence in parallel (the result does not depend
            on it); default ``default_workers()``, the cores this process may use, at most
            ``MAX_WORKERS``.
        use_masks: use the take's masks/ when present; False: background subtraction always.
        image_scale: process the images at this fraction of their resolution (the cameras are
            scaled to match, ``Rig.scaled``); "auto": the largest of 1, 1/2, 1/3, ... that
            brings every image to at most ``tracker.io.take.AUTO_MAX_HEIGHT`` rows, which
            keeps HD takes near the cost of VGA ones (``tracker.io.take.resolve_image_scale``).
        rate: the take's frame rate, Hz (``--rate``), for a take that states none or whose
            videos state a wrong one; None: take.json's, else the videos' own
            (``tracker.io.take.Take.frame_rate``; run.json records the rate used and its source).
        calibrate: fit the subject's shape (``tracker.pipeline.calibrate_take``) before tracking:
            "auto" (the default): with or without a start TRC (``tracker track --body``, a
            calibrated body, sets "off"); the calibrated body is used when its shape removes at least
            ``MIN_SHAPE_GAIN`` (10%) of the cost the start body leaves (realistic meshes
            35-45%, the real Pose2Sim take 15%, our own renders under 9%: there the start
            body is kept and the track is unchanged); "on": calibrate and always use the calibrated body; "off": never.
            run.json keeps the report either way.
        calibrate_taper: the calibration fits the limb cones' taper too
            (``CalibrationOptions.taper``). Off by default: on the real Pose2Sim take it
            flags 3 frames against 0 without, for the same keypoint distance (docs/results.md).
        calibrate_shifts: the calibration fits the cone shifts too (``CalibrationOptions.shifts``:
            where the flesh lies about the joints).
        cameras: track with these cameras of the calibration only (``--cameras``; at least
            two); None: every camera. The left-out cameras' frames are not read.
        camera_map: (calibration name, frame folder name) pairs (``--camera-map``) for
            cameras whose frames are under another name; None: names that differ only by
            decorations (``int_cam01_img``, ``cam01``) are matched by camera number
            (``tracker.io.camera_match``), the others must be equal.
        subject_near: (x, y, z) world point, metres (``--subject-near``): the automatic start
            tracks the person whose pelvis is nearest it in the first frame; None: the person
            nearest where the cameras aim (``tracker.camera.triangulation``).
        landmarks: the automatic start places the detector's landmarks on the body
            (``tracker.track.landmarks``; saved in body.urdf), which the keypoint term then fits.
            Off by default: on the real Pose2Sim take they change nothing measurable (a
            held-out camera's keypoints 19-33 px away with them and without; disagreement
            0.128 against 0.116), and on the synthetic take made to look like real video
            the limbs were 56 against 40 mm off with them (docs/results.md).
        init_up: the vertical axis of the init TRC (``--init-up``): "auto" tells it from the
            markers (``tracker.io.vertical``: Y-up files such as ``tracker export --format trc``'s
            and Pose2Sim's are converted), "z" or "y" forces it.
        segmenter_video: with the segmenter, one model per camera in MediaPipe's video mode
            makes each view's first detection of a frame (``SegmenterEvidence.trackers``):
            it skips the person detector, the largest cost of a frame on real video. Its
            detections depend on the ones before: the models start afresh at key frames (1,
            51, 101, ...: ``tracker.evidence.segmented.KEY_EVERY``), and a ``--resume``d run
            makes the detections since the last one again, so it is the unbroken run to the
            bit. False: every detection independent (and nothing to make again).
        keypoints_every: with the segmenter, each view runs the pose model (its mask and
            keypoints) on one frame in this many, staggered over the views, and a light
            person-mask model (``tracker.evidence.mask_segmenter``, 7x cheaper) on the others,
            which then have a mask and no keypoints (``SegmenterEvidence.keypoints_every``).
            1: the pose model on every view of every frame. Speed and quality of each
            setting on the real take: docs/results.md (bench/bench_segmenter.py).
        look_ahead: build frame i + 1's evidence beside frame i's fit. With masks or
            background subtraction the regions of interest always come from the same rule
            (``tracker.evidence.lookahead``: the prediction two frames ahead, made before frame
            i's fit, grown by a few pixels; a view whose box, predicted after that fit, it does
            not hold is built again around that box), so this only says who builds them: None
            (default) or True, a thread beside the fit when ``workers`` > 1; False, the frame
            loop's thread when the frame asks. The results are the same to the bit either way,
            with 1 or 2 workers and across --resume (tests/evidence/test_evidence_ahead.py). With the
            segmenter it starts frame i + 1's detections early (``SegmenterEvidence.lookahead``):
            only True does that, because there it changes the results slightly and is slower
            (real Pose2Sim take: 3.9-4.2 against 7.2-7.6 fps; the look-ahead's detections
            compete with the frame's own for the two cores). Background subtraction, 6 x
            640x480 from memory: docs/results.md (bench_tracking --stages numba --look-ahead
            both).
        evidence_process: with masks or background subtraction, build that look-ahead in a
            separate process instead of a thread (``tracker.evidence.server``: no GIL shared
            with the fit); turns the look-ahead on for those sources, the same results as
            ``look_ahead`` (and as exact across --resume). No effect with the segmenter.
    """

    tracker: TrackerOptions = field(default_factory=TrackerOptions)
    evidence: EvidenceOptions = field(default_factory=EvidenceOptions)
    scale: bool = True
    workers: int = field(default_factory=lambda: default_workers())
    use_masks: bool = True
    image_scale: float | str = "auto"
    silhouettes: str = "auto"
    start_frames: int = 10
    rate: float | None = None
    calibrate: str = "auto"
    calibrate_taper: bool = False
    calibrate_shifts: bool = False
    look_ahead: bool | None = None
    evidence_process: bool = False
    cameras: tuple[str, ...] | None = None
    camera_map: tuple[tuple[str, str], ...] | None = None
    subject_near: tuple[float, float, float] | None = None
    landmarks: bool = False
    segmenter_video: bool = True
    keypoints_every: int = 1
    init_up: str = "auto"

    def __post_init__(self):
        if self.subject_near is not None:
            try:
                point = tuple(float(v) for v in self.subject_near)
            except (TypeError, ValueError):
                point = ()
            if len(point) != 3 or not np.isfinite(point).all():
                raise OptionError(
                    "RunOptions.subject_near", "three finite numbers (x, y, z metres)", self.subject_near
                )
            object.__setattr__(self, "subject_near", point)
        if self.cameras is not None:
            if isinstance(self.cameras, str):
                raise OptionError("RunOptions.cameras", "a sequence of camera names", self.cameras)
            object.__setattr__(self, "cameras", tuple(str(c) for c in self.cameras))
        if self.camera_map is not None:
            pairs = self.camera_map.items() if isinstance(self.camera_map, dict) else self.camera_map
            try:
                pairs = tuple((str(c), str(f)) for c, f in pairs)
            except (TypeError, ValueError):
                raise OptionError(
                    "RunOptions.camera_map", "(camera, folder) pairs", self.camera_map
                ) from None
            object.__setattr__(self, "camera_map", pairs)
        every = self.keypoints_every
        if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
            raise OptionError("RunOptions.keypoints_every", "a whole number >= 1", every)
        if self.init_up not in ("auto", "z", "y"):
            raise OptionError("RunOptions.init_up", "'auto', 'z' or 'y'", self.init_up)
        if self.calibrate not in ("auto", "on", "off"):
            raise OptionError("RunOptions.calibrate", "'auto', 'on' or 'off'", self.calibrate)
        if self.silhouettes not in SILHOUETTE_SOURCES:
            raise TrackingError(
                f"silhouettes must be one of {', '.join(SILHOUETTE_SOURCES)}, got {self.silhouettes!r}"
            )
        if int(self.start_frames) < 1:
            raise TrackingError(f"start_frames must be >= 1, got {self.start_frames}")
        if not (isinstance(self.workers, int) and self.workers >= 1):
            raise OptionError("RunOptions.workers", "an integer >= 1 (threads)", self.workers)
        if self.rate is not None and (
            isinstance(self.rate, bool)
            or not isinstance(self.rate, (int, float))
            or not (np.isfinite(self.rate) and self.rate > 0)
        ):
            raise OptionError("RunOptions.rate", "a positive number of Hz", self.rate)
        # image_scale is checked by image_scale_for, against the rig


#: Silhouette sources, "auto" first; the others in the order "auto" tries them.
SILHOUETTE_SOURCES = ("auto", "masks", "background", "segmenter", "temporal")


def silhouette_source(take: TakeFrames, setting: str, video: bool, use_masks: bool = True) -> str:
    """The silhouette source a run uses (``RunOptions.silhouettes``).

    Raises:
        TrackingError: a forced source the take or the installation lacks (with what to do).
        SegmenterUnavailable: "segmenter" asked without the ``video`` extra (install command).
    """
    from tracker.evidence import segmenter

    names = list(take.cameras)
    has_masks = use_masks and all(take.has_masks(n) for n in names)
    has_background = all(take.background_frames(n) for n in names)
    if setting == "masks" and not all(take.has_masks(n) for n in names):
        lacking = [n for n in names if not take.has_masks(n)]
        raise TrackingError(f"--silhouettes masks: no masks/ for camera(s) {', '.join(lacking)}")
    if setting == "background" and not has_background:
        lacking = [n for n in names if not take.background_frames(n)]
        raise TrackingError(
            f"--silhouettes background: no background/ frames for camera(s) {', '.join(lacking)}"
        )
    if setting == "segmenter" and not segmenter.available():
        raise segmenter.SegmenterUnavailable()
    if setting != "auto":
        return setting
    if has_masks:
        return "masks"
    if has_background:
        return "background"
    if segmenter.available():
        return "segmenter"
    if video:
        warnings.warn(
            "no masks, no empty-scene frames and no segmenter: silhouettes from a background "
            "estimated over the take itself, which fails when the scene has no empty frame or "
            f"other people move; for real video install the segmenter: {segmenter.INSTALL_HINT}",
            stacklevel=3,
        )
    return "temporal"


def options_dict(options: RunOptions) -> dict:
    """The options as JSON values (run.json's ``options``)."""
    return json.loads(json.dumps(asdict(options), default=str))
