"""What the frame loop records of each frame, and the totals of a run.

``FrameOutcome`` (one tracked frame, as the loop returns it) and ``summarise``. What is kept of
a frame (``FrameRecord``, also read back from frames.csv) and the flag sets ``FAILURE_FLAGS``
and ``DIVERGENCE_FLAGS`` live in ``tracker.io.results``, beside the files they are written to.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tracker.fit.solver import FitResult
from tracker.io.results import FAILURE_FLAGS, FrameRecord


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
        flags: why the frame is suspect (FAILURE_FLAGS) and notes ("recovered",
            "dropped:<camera>", "empty:<camera>"); empty if fine.
        retried: the frame was fitted a second time from the previous pose, and that fit kept.
        disagreement: silhouette disagreement of the output pose (``tracker.fit.limbs``), as a
            fraction of the observed silhouettes' area; None without a fit or with the limb
            search disabled.
        unexplained: the share of the silhouettes' outline far from the output pose's model
            (``tracker.track.checks.unexplained_fraction``); None when not measured.
        limits: (unexplained, disagreement) limits the frame was judged against (the take's
            floor, ``tracker.track.floor``); None without a floor.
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
    disagreement: float | None = None
    unexplained: float | None = None
    limits: tuple[float | None, float | None] | None = None

    @property
    def failed(self) -> bool:
        """True when the frame carries a failure flag (FAILURE_FLAGS)."""
        return any(f in FAILURE_FLAGS for f in self.flags)

    def record(self) -> FrameRecord:
        """The frame as the loop's history keeps it."""
        f = self.fit
        return FrameRecord(
            self.flags,
            _finite(f.rms_px) if f else None,
            _finite(f.cost / max(f.n_points, 1)) if f else None,
            f.iterations if f else 0,
            1e3 * self.fit_s,
            1e3 * self.evidence_s,
            self.unexplained,
            self.disagreement,
        )

    def diagnostics(self) -> dict:
        """The frames.csv fields of this frame (blank, never NaN, where there was no fit)."""
        f = self.fit
        return {
            "iterations": f.iterations if f else 0,
            "evaluations": f.evaluations if f else 0,
            "rms_px": f.rms_px if f else "",
            "cost_per_point": f.cost / max(f.n_points, 1) if f else "",
            "n_points": f.n_points if f else 0,
            "n_views": self.n_views,
            "fit_ms": 1e3 * self.fit_s,
            "evidence_ms": 1e3 * self.evidence_s,
            "failed": self.failed,
            "flags": "|".join(self.flags),
            "retried": self.retried,
            "disagreement": "" if self.disagreement is None else self.disagreement,
            "unexplained": "" if self.unexplained is None else self.unexplained,
            "unexplained_limit": _blank(self.limits and self.limits[0]),
            "disagreement_limit": _blank(self.limits and self.limits[1]),
        }


def _blank(value) -> float | str:
    return "" if value is None else value


def _finite(value: float) -> float | None:
    v = float(value)
    return v if np.isfinite(v) else None


def summarise(outcomes: Sequence[FrameOutcome | FrameRecord], wall_s: float | None = None) -> dict:
    """Totals of a run: frames, flagged frames, iterations, RMS px, timings and fps.

    Args:
        outcomes: FrameOutcome objects, or FrameRecords (e.g. a resumed run's).
        wall_s: wall-clock seconds of the run (default: fit plus evidence time).
    """
    records = [o.record() if isinstance(o, FrameOutcome) else o for o in outcomes]
    fitted = [r for r in records if r.rms_px is not None]
    its = [float(r.iterations) for r in fitted]
    rms = [r.rms_px for r in fitted]
    fit_s = sum(r.fit_ms or 0.0 for r in records) / 1e3
    ev_s = sum(r.evidence_ms or 0.0 for r in records) / 1e3
    n = len(records)
    total = wall_s if wall_s is not None else fit_s + ev_s
    flags = [set(r.flags) for r in records]
    failed = [bool(f & set(FAILURE_FLAGS)) for f in flags]
    return {
        "frames": n,
        "flagged_frames": sum(failed),
        "flags": sorted(set().union(*flags)) if flags else [],
        "flag_counts": {k: sum(1 for f in flags if k in f) for k in sorted(set().union(*flags))}
        if flags
        else {},
        "median_iterations": float(np.median(its)) if its else 0.0,
        "mean_iterations": float(np.mean(its)) if its else 0.0,
        "rms_px_mean": float(np.mean(rms)) if rms else 0.0,
        "rms_px_median": float(np.median(rms)) if rms else 0.0,
        "fit_ms_per_frame": 1e3 * fit_s / max(n, 1),
        "evidence_ms_per_frame": 1e3 * ev_s / max(n, 1),
        "fps": n / total if total > 0 else 0.0,
        "fps_fit_only": n / fit_s if fit_s > 0 else 0.0,
    }
