"""Bodies of other proportions, to render takes of a subject that is not the tracker's body.

``changed_body`` draws radius factors within ``radius_spread`` and length factors within
``length_spread`` of a base body (``tracker.body.shape.ShapeSpace``); ``shape_errors`` measures how
far a fitted body's radii and lengths are from a true body's.
"""

from __future__ import annotations

import numpy as np

from tracker.body.body import Body
from tracker.body.shape import ShapeSpace


def changed_body(
    base: Body,
    rng: np.random.Generator,
    radius_spread: float = 0.2,
    length_spread: float = 0.05,
    width_spread: float | None = None,
) -> tuple[Body, np.ndarray]:
    """A body whose cone radii differ from ``base``'s by up to ``radius_spread`` (fraction,
    uniform, per symmetric group and half-axis) and segment lengths by up to
    ``length_spread``, the hip and shoulder widths by up to ``width_spread`` (None: as the
    lengths, drawn with them); returns it and its ``ShapeSpace(base)`` vector."""
    space = ShapeSpace(base)
    x = np.ones(space.size)
    x[: space.n_radii] = 1 + rng.uniform(-radius_spread, radius_spread, space.n_radii)
    x[space.n_radii :] = 1 + rng.uniform(-length_spread, length_spread, space.size - space.n_radii)
    if width_spread is not None:
        widths = [space.names.index(f"{w}.length") for w in ("hip_width", "shoulder_width")]
        x[widths] = 1 + rng.choice([-1, 1], 2) * rng.uniform(0.5 * width_spread, width_spread, 2)
    return space.body(x), x


def shape_errors(fitted: Body, truth: Body) -> dict[str, dict[str, float]]:
    """Relative errors (fitted / truth - 1) of the cone half-axes (``<cone>.a``, ``<cone>.b``,
    right side and unsided cones; the clavicle's, which no image outlines, left out) and of the
    segment lengths (``tracker.body.Body.segment_lengths``)."""
    true = {c.name: c.shape for c in truth.cones}
    radii = {}
    for c in fitted.cones:
        if c.name.endswith("_l") or c.name.startswith("clavicle") or c.name not in true:
            continue
        radii[f"{c.name}.a"] = c.shape.a / true[c.name].a - 1
        radii[f"{c.name}.b"] = c.shape.b / true[c.name].b - 1
    seg, seg0 = fitted.segment_lengths(), truth.segment_lengths()
    lengths = {k: v / seg0[k] - 1 for k, v in seg.items() if k in seg0 and not k.endswith("_l")}
    return {"radii": radii, "lengths": lengths}
