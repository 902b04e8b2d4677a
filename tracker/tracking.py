"""The frame loop: predict, gather evidence around the prediction, fit, flag, record.

Per frame: predict the pose (constant velocity on the manifold, or the previous pose), predict
each camera's body box from the extremal contours at the prediction, build the evidence in that
region of interest (so the cost follows the person, not the image size), fit with the
FrameSolver, and flag the frame when the evidence is missing (no view), too thin (few contour
points) or the residual jumps. A flagged frame without evidence carries the prediction.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from tracker.body import Body
from tracker.camera import Rig
from tracker.contours import extremal_contours
from tracker.errors import TrackingError
from tracker.solver import FitResult, FrameSolver, SolverOptions

EvidenceFn = Callable[[int, Mapping[str, tuple | None]], Mapping[str, object]]
"""(frame index, predicted box per camera name) -> Evidence per camera name."""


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
    """

    solver: SolverOptions = field(default_factory=SolverOptions)
    prediction: str = "velocity"
    jump_factor: float = 3.0
    jump_min_px: float = 2.0
    history: int = 15
    retry_factor: float = 1.3

    def __post_init__(self):
        if self.prediction not in ("velocity", "previous"):
            raise ValueError(
                f"TrackerOptions.prediction must be 'velocity' or 'previous', got {self.prediction!r}"
            )


@dataclass(frozen=True)
class FrameOutcome:
    """One tracked frame.

    Attributes:
        frame: frame index in the take.
        q: (nq,) estimated configuration (the prediction when the frame had no evidence).
        keypoints: (K, 3) 3-D keypoints at q, metres.
        fit: the solver's result (None when there was no evidence to fit).
        n_views: cameras with evidence.
        fit_s, evidence_s: seconds spent fitting and building the evidence.
        flags: why the frame is suspect ("no_evidence", "few_points", "jump"); empty if fine.
        retried: the frame was fitted a second time from the previous pose, and that fit kept.
    """

    frame: int
    q: np.ndarray
    keypoints: np.ndarray
    fit: FitResult | None
    n_views: int
    fit_s: float
    evidence_s: float
    flags: tuple[str, ...]
    retried: bool = False

    @property
    def failed(self) -> bool:
        """True when the frame is flagged."""
        return bool(self.flags)

    def diagnostics(self) -> dict:
        """The frames.csv fields of this frame."""
        f = self.fit
        return {
            "iterations": f.iterations if f else 0,
            "evaluations": f.evaluations if f else 0,
            "rms_px": f.rms_px if f else float("nan"),
            "cost_per_point": f.cost / max(f.n_points, 1) if f else float("nan"),
            "n_points": f.n_points if f else 0,
            "n_views": self.n_views,
            "fit_ms": 1e3 * self.fit_s,
            "evidence_ms": 1e3 * self.evidence_s,
            "failed": self.failed,
            "flags": "|".join(self.flags),
            "retried": self.retried,
        }


class Tracker:
    """Tracks a body through a multi-camera take.

    Args:
        body: the (subject-scaled) body.
        rig: the cameras.
        q0: (nq,) configuration at the first frame (from IK on a TRC frame, or given).
        options: loop and solver settings.
    """

    def __init__(self, body: Body, rig: Rig, q0: np.ndarray, options: TrackerOptions | None = None):
        q0 = np.asarray(q0, float)
        if q0.shape != (body.nq,) or not np.all(np.isfinite(q0)):
            raise TrackingError(f"initial q must be a finite ({body.nq},) vector, got shape {q0.shape}")
        self.body = body
        self.rig = rig
        self.options = options or TrackerOptions()
        self.solver = FrameSolver(body, rig, self.options.solver)
        self._previous: list[np.ndarray] = [body.clip(q0)]
        self._first = True
        self._rms: list[float] = []
        self._unit_cost: list[float] = []

    def restore(self, qs: np.ndarray, diagnostics: list[dict]) -> None:
        """Continue after frames already tracked (``--resume``): their q (F, nq) and their
        frames.csv rows, so the prediction and the jump test are as in an unbroken run."""
        if len(qs) == 0:
            return
        self._previous = [np.asarray(q, float) for q in qs[-2:]]
        self._first = False
        good = [d for d in diagnostics if d.get("rms_px") and d.get("failed") in ("0", 0, False)]
        self._rms = [float(d["rms_px"]) for d in good]
        self._unit_cost = [float(d["cost_per_point"]) for d in good if d.get("cost_per_point")]

    def predict(self) -> np.ndarray:
        """The predicted configuration of the next frame, within the joint limits."""
        if self._first or self.options.prediction == "previous" or len(self._previous) < 2:
            return self._previous[-1].copy()
        q1, q2 = self._previous[-2], self._previous[-1]
        velocity = pin.difference(self.body.model, q1, q2)
        return self.body.clip(pin.integrate(self.body.model, q2, velocity))

    def predicted_boxes(self, q: np.ndarray) -> dict[str, tuple | None]:
        """Per camera name, the (x0, y0, x1, y1) pixel box of the body's contours at q (None
        when no contour falls in front of that camera)."""
        con = extremal_contours(self.body, q, self.rig, samples_per_line=4, sliding=False, visibility=False)
        boxes = con.bounding_boxes(len(self.rig))
        return {
            name: (None if not np.all(np.isfinite(b)) else tuple(float(v) for v in b))
            for name, b in zip(self.rig.names, boxes, strict=True)
        }

    def step(self, frame: int, evidence_fn: EvidenceFn) -> FrameOutcome:
        """Track one frame; ``evidence_fn(frame, boxes)`` builds its evidence."""
        q_pred = self.predict()
        t0 = time.perf_counter()
        evidence = evidence_fn(frame, self.predicted_boxes(q_pred))
        t1 = time.perf_counter()
        per_camera = [evidence.get(name) for name in self.rig.names]
        n_views = sum(1 for e in per_camera if e is not None and not e.empty)
        flags: list[str] = []
        fit = None
        q = q_pred
        retried = False
        if n_views == 0:
            flags.append("no_evidence")
        else:
            fit = self.solver.fit(q_pred, per_camera)
            other = self._maybe_retry(fit, per_camera)
            retried = other is not None
            fit = other or fit
            if fit.n_points < self.options.solver.min_points:
                flags.append("few_points")
            else:
                q = fit.q
                recent = self._rms[-self.options.history :]
                if recent and fit.rms_px > max(
                    self.options.jump_min_px, self.options.jump_factor * float(np.median(recent))
                ):
                    flags.append("jump")
                else:
                    self._rms.append(fit.rms_px)
                    self._unit_cost.append(fit.cost / max(fit.n_points, 1))
        t2 = time.perf_counter()
        self._first = False
        self._previous = [self._previous[-1], q]
        kp = self.body.keypoints(q)
        return FrameOutcome(frame, q, kp, fit, n_views, t2 - t1, t1 - t0, tuple(flags), retried)

    def _maybe_retry(self, fit: FitResult, per_camera: list) -> FitResult | None:
        """A second fit from the previous pose when this one's cost per point is unusually
        high; returns it if it is better, else None."""
        factor = self.options.retry_factor
        recent = self._unit_cost[-self.options.history :]
        unit = fit.cost / max(fit.n_points, 1)
        if factor <= 0 or not recent or self._first or unit <= factor * float(np.median(recent)):
            return None
        other = self.solver.fit(self._previous[-1], per_camera)
        if other.cost / max(other.n_points, 1) < unit:
            return other
        return None

    def run(
        self,
        frames: Iterable[int],
        evidence_fn: EvidenceFn,
        on_frame: Callable[[FrameOutcome], None] | None = None,
    ) -> list[FrameOutcome]:
        """Track frames in order; ``on_frame`` is called after each (to stream outputs)."""
        out = []
        for i in frames:
            outcome = self.step(i, evidence_fn)
            if on_frame is not None:
                on_frame(outcome)
            out.append(outcome)
        return out


def summarise(outcomes: list[FrameOutcome], wall_s: float | None = None) -> dict:
    """Totals of a run: frames, flagged frames, iterations, RMS px, timings and fps."""
    fits = [o.fit for o in outcomes if o.fit is not None]
    fit_s = sum(o.fit_s for o in outcomes)
    ev_s = sum(o.evidence_s for o in outcomes)
    n = len(outcomes)
    total = wall_s if wall_s is not None else fit_s + ev_s
    return {
        "frames": n,
        "flagged_frames": sum(1 for o in outcomes if o.failed),
        "flags": sorted({f for o in outcomes for f in o.flags}),
        "median_iterations": float(np.median([f.iterations for f in fits])) if fits else 0.0,
        "mean_iterations": float(np.mean([f.iterations for f in fits])) if fits else 0.0,
        "rms_px_mean": float(np.mean([f.rms_px for f in fits])) if fits else 0.0,
        "rms_px_median": float(np.median([f.rms_px for f in fits])) if fits else 0.0,
        "fit_ms_per_frame": 1e3 * fit_s / max(n, 1),
        "evidence_ms_per_frame": 1e3 * ev_s / max(n, 1),
        "fps": n / total if total > 0 else 0.0,
        "fps_fit_only": n / fit_s if fit_s > 0 else 0.0,
    }
