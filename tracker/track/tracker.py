"""The frame loop: predict, gather evidence around the prediction, fit, check, recover, record.

Per frame: predict the pose (constant velocity on the manifold, or the previous pose) and each
camera's body box, build the evidence in that region of interest, fit with the FrameSolver
(continued by ``extra_iter`` at the iteration cap: on fast motion the cap loses limbs).

Checks: the RMS chamfer jumps ("jump"), keypoints leave the capture volume ("outside_volume"),
joints newly pinned at their limits ("limits"), part of the silhouettes' outline far from the
model ("unexplained", the reverse chamfer test), a non-finite result ("solver_error"). A suspect
fit is redone from the last good pose (more damping; coarse to fine; the current root with the
last good joint angles) and the best clean candidate kept ("recovered"). A silhouette
disagreement above 3% of the observed area, or "unexplained", starts the lost-limb search
(``tracker.fit.limbs``; "refound:<limb>"); still above, the frame is "mismatch". The reported
"unexplained" and "mismatch" are then judged against the take's own floor
(``tracker.track.floor``). "unexplained" / "mismatch" fits are kept for the prediction; after
the other flags the prediction does not use the fit's velocity. Frames without evidence
("no_evidence", "few_points") coast on a decaying velocity (``coast_decay``).

The loop's state (poses, velocity, last good pose, RMS history, the floor) is a function of the
frames written so far (their q and frames.csv rows): ``restore`` replays them, so a resumed run
continues exactly as an unbroken one. Settings: ``tracker.track.options.TrackerOptions``; a
frame's result: ``tracker.track.record.FrameOutcome``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace

import numpy as np
import pinocchio as pin

from tracker.body.body import Body
from tracker.camera.rig import Rig
from tracker.contours.extremal import extremal_contours
from tracker.errors import TrackingError
from tracker.evidence.evidence import EvidenceFn
from tracker.fit.limbs import search_limbs, silhouette_model
from tracker.fit.solver import FitResult, FrameSolver
from tracker.io.results import DIVERGENCE_FLAGS, FrameRecord
from tracker.track.checks import capture_counts, keypoints_far, unexplained_fraction
from tracker.track.floor import TakeFloor, judge
from tracker.track.options import TrackerOptions
from tracker.track.record import FrameOutcome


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
        self.options = o = options or TrackerOptions()
        so = o.solver
        self.solver = FrameSolver(body, rig, so)
        self._more = FrameSolver(body, rig, replace(so, max_iter=max(o.extra_iter, 1)))
        long_iter = so.max_iter + o.extra_iter
        self._damped = FrameSolver(body, rig, replace(so, max_iter=long_iter, damping=o.recovery_damping))
        self._coarse = FrameSolver(
            body, rig, replace(so, max_iter=long_iter, loss_scale=so.loss_scale * o.coarse_scale)
        )
        self._last = body.clip(q0)  # the previous frame's output
        self._velocity: np.ndarray | None = None  # (nv,) per frame; None: unknown
        self._good = self._last  # the last pose that passed every check
        self._good_cache: dict = {}  # what the checks compute of it (``_of_good``)
        self._inside_of: list = []  # (q, views needed, inside) of the last checked poses
        self._coasting = 0  # frames in a row without evidence
        self._last_good = False  # the previous frame was fitted and passed the checks (q0 is
        # an initial guess: no velocity from it)
        self._first = True
        self._rms: list[float] = []
        self._unit_cost: list[float] = []
        self.floor = TakeFloor(o.floor) if o.floor is not None else None
        self._unexplained: tuple[bytes, float] | None = None  # (q bytes, value) of the last test

    # --- state ------------------------------------------------------------------------
    def _advance(self, q: np.ndarray, kind: str, rms: float | None = None, unit: float | None = None):
        """Update the loop state after a frame whose output is q.

        ``kind``: "good" (fitted, passed the divergence checks), "coast" (no evidence used: q is the
        prediction) or "bad" (fitted but flagged). The state depends only on these, so that
        ``restore`` can replay a written run.
        """
        if kind == "good":
            self._velocity = pin.difference(self.body.model, self._last, q) if self._last_good else None
            self._good = q
            # only the last ``history`` values are ever used: keep no more (flat memory)
            keep = self.options.history - 1
            if rms is not None:
                self._rms = [*(self._rms[-keep:] if keep else []), rms]
            if unit is not None:
                self._unit_cost = [*(self._unit_cost[-keep:] if keep else []), unit]
        elif kind == "coast" and self._velocity is not None:
            self._velocity = self.options.coast_decay * self._velocity
        elif kind == "bad":
            self._velocity = None
        self._coasting = self._coasting + 1 if kind == "coast" else 0
        self._last_good = kind == "good"
        self._last = q
        self._first = False

    def restore(self, qs: np.ndarray, records: Sequence[FrameRecord]) -> None:
        """Continue after frames already tracked (``--resume``): their q (F, nq) and records
        (``tracker.io.results.frame_record``), replayed: the run continues as an unbroken one."""
        for q, record in zip(qs, records, strict=True):
            flags = set(record.flags)
            if flags & {"no_evidence", "few_points", "solver_error"}:
                kind = "coast"
            elif flags & set(DIVERGENCE_FLAGS):
                kind = "bad"
            else:
                kind = "good"
            # a fresh copy: a row of a 2-D array can sit off the 16-byte alignment that fresh
            # arrays have, and Eigen's unaligned code paths round differently (1e-12)
            self._advance(np.array(q, dtype=float, copy=True), kind, record.rms_px, record.cost_per_point)
            if self.floor is not None:
                self.floor.add_frame(record.flags, record.unexplained, record.disagreement)

    def predict(self, steps: int = 1) -> np.ndarray:
        """The predicted configuration ``steps`` frames after the last one (1: the next frame),
        within the joint limits."""
        if self.options.prediction == "previous" or self._velocity is None:
            return self._last.copy()
        return self.body.clip(pin.integrate(self.body.model, self._last, steps * self._velocity))

    @property
    def coasting(self) -> bool:
        """True when the last frame had no evidence: the next one gets no predicted boxes."""
        return self._coasting > 0

    def predicted_boxes(self, q: np.ndarray) -> dict[str, tuple | None]:
        """Per camera name, the (x0, y0, x1, y1) pixel box of the body's contours at q (None
        when no contour falls in front of that camera)."""
        con = extremal_contours(self.body, q, self.rig, samples_per_line=4, sliding=False, visibility=False)
        boxes = con.bounding_boxes(len(self.rig))
        return {
            name: (None if not np.all(np.isfinite(b)) else tuple(float(v) for v in b))
            for name, b in zip(self.rig.names, boxes, strict=True)
        }

    # --- the frame ----------------------------------------------------------------------
    def step(self, frame: int, evidence_fn: EvidenceFn) -> FrameOutcome:
        """Track one frame; ``evidence_fn(frame, boxes)`` builds its evidence (``EvidenceFn``)."""
        q_pred = self.predict()
        t0 = time.perf_counter()
        evidence = evidence_fn(frame, None if self._coasting else self.predicted_boxes(q_pred))
        t1 = time.perf_counter()
        per_camera = [evidence.get(name) for name in self.rig.names]
        n_views = sum(1 for e in per_camera if e is not None and not e.empty)
        flags: list[str] = []
        fit, retried, q, disagreement = None, False, q_pred, None
        if n_views == 0:
            flags.append("no_evidence")
        else:
            fit, retried = self._fit(q_pred, per_camera)
            problems = self.check(fit, per_camera)
            if problems and self.options.recover and fit is not None and "few_points" not in problems:
                better = self._recover(fit, problems, q_pred, per_camera)
                if better is not None:
                    fit, problems = better, self.check(better, per_camera)
                    if not problems:
                        flags.append("recovered")
            if fit is not None and self.options.limbs is not None and "few_points" not in problems:
                fit, problems, disagreement = self._silhouettes(fit, problems, per_camera, flags)
            flags[:0] = problems
            if fit is not None and not {"few_points", "solver_error"} & set(problems):
                q = fit.q
        unexplained, limits = None, None
        if fit is not None and self.floor is not None and not {"few_points", "solver_error"} & set(flags):
            flags, limits, unexplained = self._against_floor(flags, q, per_camera, disagreement)
        t2 = time.perf_counter()
        if fit is None or {"few_points", "solver_error"} & set(flags):
            self._advance(q, "coast")
        elif any(f in DIVERGENCE_FLAGS for f in flags):
            self._advance(q, "bad")
        else:  # fine, or "unexplained" / "mismatch" only: reported, but the fit is the best there is
            self._advance(q, "good", fit.rms_px, fit.cost / max(fit.n_points, 1))
        kp = self.body.keypoints(q)
        if self.floor is not None:
            self.floor.add_frame(flags, unexplained, disagreement)
        return FrameOutcome(frame, q, kp, fit, n_views, t2 - t1, t1 - t0, tuple(flags), retried, disagreement,
                            unexplained, limits)  # fmt: skip

    def _against_floor(self, flags: list[str], q: np.ndarray, per_camera: list, disagreement):
        """``tracker.track.floor.judge`` of the frame: (flags, limits, unexplained fraction)."""
        o, cached = self.options, self._unexplained
        u = cached[1] if cached is not None and cached[0] == q.tobytes() else None
        if u is None and o.unexplained_max > 0:
            u = self.unexplained(q, per_camera)
        trigger = o.limbs.trigger_for(max(cam.height for cam in self.rig.cameras)) if o.limbs else None
        return (*judge(self.floor, flags, u, o.unexplained_max, disagreement, trigger), u)

    def check(self, fit: FitResult | None, evidence: list | None = None) -> list[str]:
        """Failure flags of a fit against the recent history (empty: the fit looks right).

        Args:
            fit: the fit.
            evidence: per camera of the rig, its Evidence (or None): enables "unexplained".
        """
        o = self.options
        if fit is None or not np.all(np.isfinite(fit.q)) or not np.isfinite(fit.cost):
            return ["solver_error"]
        if fit.n_points < o.solver.min_points:
            return ["few_points"]
        flags = []
        recent = self._rms[-o.history :]
        if recent and fit.rms_px > max(o.jump_min_px, o.jump_factor * float(np.median(recent))):
            flags.append("jump")
        if o.volume_views > 0:
            need = min(o.volume_views, len(self.rig))
            inside = self._inside(fit.q, need)
            was_inside = self._of_good("inside", lambda q: self._inside(q, need))
            if np.any(was_inside & ~inside):
                flags.append("outside_volume")
        if (
            o.limit_jump > 0
            and np.count_nonzero(self._at_limit(fit.q) & ~self._of_good("at_limit", self._at_limit))
            >= o.limit_jump
        ):
            flags.append("limits")
        if evidence is not None and o.unexplained_max > 0:
            if self.unexplained(fit.q, evidence) > o.unexplained_max:
                flags.append("unexplained")
        return flags

    def unexplained(self, q: np.ndarray, evidence: list) -> float:
        """Fraction of the silhouettes' boundary pixels farther than ``unexplained_px`` from
        every contour generator of the body at q (``tracker.track.checks.unexplained_fraction``)."""
        value = unexplained_fraction(self.body, self.rig, q, evidence, self.options.unexplained_px)
        self._unexplained = (np.asarray(q).tobytes(), value)
        return value

    def keypoints_far(self, q: np.ndarray, per_camera: list) -> bool:
        """``tracker.track.checks.keypoints_far`` with the loop's keypoint term and settings."""
        if not self.options.solver.keypoints:
            return False
        return keypoints_far(self.solver.keypoint_term, q, per_camera, self.options.keypoint_far)

    def _of_good(self, name: str, f: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """``f(self._good)``, computed once per last good pose (the checks of a frame's
        candidates all compare with it)."""
        cache = self._good_cache
        if cache.get("q") is not self._good:
            cache.clear()
            cache["q"] = self._good
        if name not in cache:
            cache[name] = f(self._good)
        return cache[name]

    def _inside(self, q: np.ndarray, need: int) -> np.ndarray:
        """Per keypoint at q, whether ``need`` cameras or more see it (``capture_counts``),
        remembered for the last checked poses: the next frame compares with the one kept."""
        for seen, n, inside in self._inside_of:
            if seen is q and n == need:
                return inside
        inside = capture_counts(self.rig, self.body.keypoints(q)) >= need
        self._inside_of = [*self._inside_of[-7:], (q, need, inside)]
        return inside

    def _at_limit(self, q: np.ndarray) -> np.ndarray:
        tol = 1e-6
        return (q[7:] <= self.body.lower[7:] + tol) | (q[7:] >= self.body.upper[7:] - tol)

    def _solve(self, solver: FrameSolver, q0, per_camera, q_prior=None) -> FitResult | None:
        """One fit; None when the solver fails numerically (a singular system, NaN)."""
        try:
            with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
                fit = solver.fit(q0, per_camera, q_prior)
        except (np.linalg.LinAlgError, FloatingPointError, ValueError):
            return None
        if not (np.all(np.isfinite(fit.q)) and np.isfinite(fit.cost)):
            return None
        return fit

    def _fit(self, q_pred: np.ndarray, per_camera: list) -> tuple[FitResult | None, bool]:
        """The frame's fit from the prediction: retried from the previous pose when its cost
        per point jumps, continued when it stops at the iteration cap."""
        fit = self._solve(self.solver, q_pred, per_camera)
        if fit is None:
            return None, False
        other = self._maybe_retry(fit, per_camera)
        retried = other is not None
        fit = other or fit
        if self.options.extra_iter > 0 and fit.reason == "iteration cap":
            more = self._solve(self._more, fit.q, per_camera, q_prior=q_pred if not retried else self._last)
            if more is not None and more.cost <= fit.cost:
                fit = replace(
                    more,
                    iterations=fit.iterations + more.iterations,
                    evaluations=fit.evaluations + more.evaluations,
                    costs=fit.costs + more.costs[1:],
                )
        return fit, retried

    def _maybe_retry(self, fit: FitResult, per_camera: list) -> FitResult | None:
        """A second fit from the previous pose when this one's cost per point is unusually
        high; returns it if it is better, else None."""
        factor = self.options.retry_factor
        recent = self._unit_cost[-self.options.history :]
        unit = fit.cost / max(fit.n_points, 1)
        if factor <= 0 or not recent or self._first or unit <= factor * float(np.median(recent)):
            return None
        other = self._solve(self.solver, self._last, per_camera)
        if other is not None and other.cost / max(other.n_points, 1) < unit:
            return other
        return None

    def _recover(
        self, fit: FitResult, problems: list[str], q_pred: np.ndarray, per_camera: list
    ) -> FitResult | None:
        """Fits from the last good pose (more damping; coarse to fine); the best candidate
        that passes the checks, else the one with the lowest cost per point, if better than
        ``fit``; None when nothing beats ``fit``."""
        candidates = []
        damped = self._solve(self._damped, self._good, per_camera)
        if damped is not None:
            candidates.append(damped)
        coarse = self._solve(self._coarse, self._good, per_camera)
        if coarse is not None:
            fine = self._solve(self._damped, coarse.q, per_camera, q_prior=self._good)
            if fine is not None:
                candidates.append(replace(fine, iterations=coarse.iterations + fine.iterations))
        # the limbs re-initialised: the current root with the last good joint angles
        reset = fit.q.copy()
        reset[7:] = self._good[7:]
        limbs = self._solve(self._damped, reset, per_camera)
        if limbs is not None:
            candidates.append(limbs)
        if not candidates:
            return None

        def unit(f: FitResult) -> float:
            return f.cost / max(f.n_points, 1)

        checks = [self.check(f, per_camera) for f in candidates]
        clean = [f for f, c in zip(candidates, checks, strict=True) if not c]
        if clean:
            return min(clean, key=unit)
        if set(problems) <= {"unexplained"}:  # only a clean candidate replaces a converged fit
            return None
        best = min(candidates, key=unit)
        return best if unit(best) < unit(fit) else None

    def _silhouettes(self, fit: FitResult, problems: list[str], per_camera: list, notes: list[str]):
        """The silhouette test of a fit and the lost-limb search (``tracker.fit.limbs``).

        The fit's silhouette disagreement (fraction of the observed area) is measured; when it
        exceeds ``limbs.trigger_for`` the image's rows or the fit is "unexplained", and ``recover`` is on, the limb
        search runs and its fit replaces this one unless it diverges (notes "refound:<limb>").
        A disagreement still above the trigger adds the failure flag "mismatch".

        Returns:
            (fit, problems, disagreement fraction).
        """
        o = self.options.limbs
        trigger = o.trigger_for(max(cam.height for cam in self.rig.cameras))
        model = silhouette_model(self.body, self.rig, per_camera, o)
        area = max(model.area, 1)
        disagreement = model.disagreement(fit.q) / area
        far = self.keypoints_far(fit.q, per_camera)
        # with detected keypoints, they (not the weaker "unexplained" outline test) say when a
        # limb is lost; the silhouettes' disagreement still triggers the search
        detected = any(getattr(e, "keypoints", None) is not None for e in per_camera)
        lost = far if detected else "unexplained" in problems
        if self.options.recover and (lost or disagreement > trigger):
            found, _, after, changed = search_limbs(self.solver, fit.q, per_camera, o, model)
            if found is not None:
                found_problems = self.check(found, per_camera)
                if not set(found_problems) & set(DIVERGENCE_FLAGS):
                    fit, problems, disagreement = found, found_problems, after / area
                    notes.extend(f"refound:{limb}" for limb in changed)
        if disagreement > trigger and "mismatch" not in problems:
            problems = [*problems, "mismatch"]
        return fit, problems, disagreement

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
