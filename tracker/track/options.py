"""The frame loop's settings: ``TrackerOptions`` (importable from ``tracker.track.tracker`` too)."""

from __future__ import annotations

from dataclasses import dataclass, field

from tracker.errors import OptionError
from tracker.fit.limbs import LimbSearchOptions
from tracker.fit.solver import SolverOptions
from tracker.track.floor import FloorOptions


@dataclass(frozen=True)
class TrackerOptions:
    """Settings of the frame loop.

    Attributes:
        solver: the per-frame fit settings.
        prediction: "velocity" (constant velocity on the manifold) or "previous".
        jump_factor: a frame whose RMS chamfer distance exceeds this multiple of the median of
            the last frames (and ``jump_min_px``) is flagged "jump".
        jump_min_px: RMS below this is never a jump, pixels.
        history: frames in the running median of the RMS.
        retry_factor: when a fit's cost per point exceeds this multiple of the recent median,
            the frame is fitted again from the previous pose (the constant-velocity guess can
            overshoot into another minimum) and the better fit is kept; 0 disables it.
        extra_iter: a fit that stops at the solver's iteration cap is continued for up to
            this many more iterations; 0 disables it.
        coast_decay: velocity kept per frame without evidence (1: constant velocity, 0: hold).
        recover: redo suspect fits from the last good pose (more damping; coarse to fine).
        recovery_damping: initial LM damping of the recovery fit (the solver's is 1e-3).
        coarse_scale: robust-loss scale factor of the coarse pass of the recovery.
        volume_views: a keypoint is in the capture volume when it lies in front of and inside
            the image of at least this many cameras (at most the rig's size); 0 disables the
            test. Three, not two: a ring's two-camera volume reaches far out along the axes of
            opposite cameras, where two nearly collinear views cannot fix the depth.
        limit_jump: this many joints newly at a limit (compared with the last good pose) is
            a divergence; 0 disables the test.
        unexplained_max: a fit whose contour generators leave more than this fraction of the
            silhouettes' boundary pixels farther than ``unexplained_px`` from any of them is
            flagged "unexplained": a limb lost inside the torso leaves the image's limb
            unexplained, which the one-sided chamfer cost cannot see (at the true pose the
            fraction is 0.03-0.06 on the synthetic takes, a lost arm 0.12-0.17); 0 disables.
        unexplained_px: distance from the model's contour generators beyond which a
            silhouette boundary pixel is unexplained, pixels.
        floor: the take's own floor of the "unexplained" and "mismatch" flags
            (``tracker.track.floor``): a frame is flagged when above the frames before it, not
            only above the absolute thresholds; None: the absolute thresholds alone. The
            recovery and the lost-limb search still start at the absolute thresholds.
        limbs: settings of the silhouette test and the lost-limb search (``tracker.fit.limbs``):
            the search runs (with ``recover``) on fits whose silhouette disagreement exceeds
            ``limbs.trigger`` or that are still "unexplained" after the recovery; None disables
            both (no "mismatch" flag, no disagreement column).
        keypoint_far: with detected 2-D keypoints (a segmenter's), the lost-limb search runs
            when a detected wrist or ankle is farther than this many keypoint-term scales
            (``SolverOptions.keypoint_scale``) from the model's in two views, in place of the
            "unexplained" trigger (a segmenter's outline never matches the model's as closely);
            0 disables it.
    """

    solver: SolverOptions = field(default_factory=SolverOptions)
    prediction: str = "velocity"
    jump_factor: float = 3.0
    jump_min_px: float = 2.0
    history: int = 15
    retry_factor: float = 2.0
    extra_iter: int = 20
    coast_decay: float = 0.5
    recover: bool = True
    recovery_damping: float = 1.0
    coarse_scale: float = 4.0
    volume_views: int = 3
    limit_jump: int = 4
    unexplained_max: float = 0.10
    unexplained_px: float = 4.0
    limbs: LimbSearchOptions | None = field(default_factory=LimbSearchOptions)
    keypoint_far: float = 3.0
    floor: FloorOptions | None = field(default_factory=FloorOptions)

    def __post_init__(self):
        if self.prediction not in ("velocity", "previous"):
            raise OptionError("TrackerOptions.prediction", "'velocity' or 'previous'", self.prediction)
        if not 0.0 <= self.coast_decay <= 1.0:
            raise OptionError("TrackerOptions.coast_decay", "in [0, 1]", self.coast_decay)
        for name in ("extra_iter", "volume_views", "limit_jump"):
            if getattr(self, name) < 0:
                raise OptionError(f"TrackerOptions.{name}", "an integer >= 0", getattr(self, name))
        if not self.coarse_scale > 0:
            raise OptionError("TrackerOptions.coarse_scale", "a number > 0", self.coarse_scale)
        if self.history < 1:
            raise OptionError("TrackerOptions.history", "an integer >= 1 (frames)", self.history)
