"""Synthetic multi-camera takes rendered from the body model.

- :mod:`tracker.synth.render`: exact ray casting of the cones (part labels, depth, shading).
- :mod:`tracker.synth.scene`: the textured room, clutter, illumination drift and sensor noise
  (:class:`SynthOptions`).
- :mod:`tracker.synth.take`: the take folder (:class:`Take`, :func:`read_take`);
  :mod:`tracker.synth.writer`: :func:`write_synthetic_take`;
  the layout is documented in docs/formats.md.
"""

from tracker.synth.render import PosedCones, Render, render, render_cones, render_pixels
from tracker.synth.scene import Scene, SynthOptions
from tracker.synth.take import Take, read_take
from tracker.synth.writer import write_synthetic_take

__all__ = [
    "PosedCones",
    "Render",
    "Scene",
    "SynthOptions",
    "Take",
    "read_take",
    "render",
    "render_cones",
    "render_pixels",
    "write_synthetic_take",
]
