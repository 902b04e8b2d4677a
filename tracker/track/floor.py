"""The take's own floor of the silhouette checks: a frame is judged against the frames before it.

The outline test ("unexplained": the share of the silhouettes' outline far from the model) and
the area test ("mismatch": the silhouette disagreement) have absolute thresholds that hold on a
body the model fits. On a person the model fits less well (a body not made of our cones) every
frame sits above them, and a flag on every frame says nothing. ``TakeFloor`` keeps, per test,
the values of the last ``window`` frames that were not flagged, and judges a frame against

    limit = max(absolute, median + k * spread),   spread = max(1.4826 MAD, spread_min * median)

(robust statistics of the take itself: nothing measured on our renders), at most ``ceiling``
(a frame above it is broken whatever the take). Until ``min_frames`` values are in, the limit is
``max(absolute, warmup * median)`` of the values so far and the frame's own. The test's own
absolute threshold is the lower bound, so a take the model fits is judged as before.

The state is a function of the values added in order: the frame loop's ``restore`` replays it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from tracker.errors import OptionError
from tracker.io.results import FAILURE_FLAGS


@dataclass(frozen=True)
class FloorOptions:
    """Settings of the take's floor (module docstring).

    Attributes:
        k: spreads above the median a frame may lie before it is flagged.
        spread_min: the spread is at least this fraction of the median (a take whose frames all
            agree has MAD ~0; its limit is then the median plus ``k * spread_min`` of it).
        min_frames: values needed before the floor judges with its spread.
        warmup: before that, the limit is this multiple of the median so far.
        window: the last values kept.
        ceiling: per test ("unexplained", "disagreement"), the limit's upper bound (fraction).
    """

    k: float = 4.0
    spread_min: float = 0.1
    min_frames: int = 5
    warmup: float = 2.0
    window: int = 50
    ceiling: tuple[tuple[str, float], ...] = (("unexplained", 0.5), ("disagreement", 0.6))

    def __post_init__(self):
        for name in ("k", "spread_min", "warmup"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise OptionError(f"FloorOptions.{name}", "a finite number >= 0", v)
        for name in ("min_frames", "window"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise OptionError(f"FloorOptions.{name}", "an integer >= 1", v)


class TakeFloor:
    """The values of the frames judged so far, per test, and the limits they give."""

    def __init__(self, options: FloorOptions | None = None):
        self.options = o = options or FloorOptions()
        self._values: dict[str, deque] = {name: deque(maxlen=o.window) for name, _ in o.ceiling}
        self._ceiling = dict(o.ceiling)

    def limit(self, test: str, absolute: float, current: float | None = None) -> float:
        """The threshold of ``test`` for the next frame; ``current`` (the frame's own value)
        joins the median while the floor warms up."""
        o = self.options
        values = list(self._values[test])
        if len(values) >= o.min_frames:
            med = float(np.median(values))
            mad = float(np.median(np.abs(np.asarray(values) - med)))
            floor = med + o.k * max(1.4826 * mad, o.spread_min * med)
        else:
            seen = values + ([current] if current is not None else [])
            floor = o.warmup * float(np.median(seen)) if seen else 0.0
        return float(min(self._ceiling[test], max(absolute, floor)))

    def add(self, test: str, value: float | None) -> None:
        """A frame judged good adds its value (None, NaN: nothing)."""
        if value is not None and np.isfinite(value):
            self._values[test].append(float(value))

    def median(self, test: str) -> float | None:
        """The median of the values kept, None before any."""
        values = self._values[test]
        return float(np.median(list(values))) if values else None

    def add_frame(self, flags, unexplained: float | None, disagreement: float | None) -> None:
        """A frame's values, added when it carries no failure flag (after ``judge``)."""
        if not any(f in FAILURE_FLAGS for f in flags):
            self.add("unexplained", unexplained)
            self.add("disagreement", disagreement)


def judge(floor: TakeFloor, flags, unexplained: float | None, unexplained_abs: float,
          disagreement: float | None, disagreement_abs: float | None):  # fmt: skip
    """A frame's "unexplained" and "mismatch" flags against the take's floor: each kept only
    when the frame's value is above its limit. Returns (the flags kept, (unexplained limit,
    disagreement limit)); a limit is None where its value is."""
    u_limit = floor.limit("unexplained", unexplained_abs, unexplained) if unexplained is not None else None
    d_limit = None
    if disagreement is not None and disagreement_abs is not None:
        d_limit = floor.limit("disagreement", disagreement_abs, disagreement)
    kept = [
        f for f in flags
        if not (f == "unexplained" and (u_limit is None or unexplained <= u_limit))
        and not (f == "mismatch" and (d_limit is None or disagreement <= d_limit))
    ]  # fmt: skip
    return kept, (u_limit, d_limit)


#: What the summary says when the whole take sits above the absolute thresholds.
MISMATCH_ADVICE = "the body does not fit the person: run tracker calibrate, or pass --body"


def whole_take_mismatch(
    records, unexplained_abs: float | None, disagreement_abs: float | None
) -> dict | None:
    """The take's median "unexplained" and disagreement over its frames (``FrameRecord``s)
    against the absolute thresholds: a dict (the medians, the thresholds, ``MISMATCH_ADVICE``)
    when a median is above its threshold (the model misses the person in every frame, not a
    limb in a few), else None."""
    out = {}
    for name, limit in (("unexplained", unexplained_abs), ("disagreement", disagreement_abs)):
        values = [getattr(r, name) for r in records if getattr(r, name, None) is not None]
        if values and limit is not None:
            out[name] = (float(np.median(values)), float(limit))
    if not any(med > limit for med, limit in out.values()):
        return None
    return {**{f"median_{k}": round(v[0], 4) for k, v in out.items()},
            **{f"{k}_threshold": round(v[1], 4) for k, v in out.items()}, "advice": MISMATCH_ADVICE}  # fmt: skip
