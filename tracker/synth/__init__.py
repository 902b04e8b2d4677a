"""Synthetic multi-camera takes rendered from the body model.

- :mod:`tracker.synth.raycast`: the posed cones (:class:`PosedCones`) and exact ray casting against
  them (first hits: part labels, depths, normals).
- :mod:`tracker.synth.render`: :func:`render`, a camera's part labels, depth and shaded image.
- :mod:`tracker.synth.scene`: the textured room, clutter, illumination drift and sensor noise
  (:class:`SynthOptions`).
- :mod:`tracker.synth.writer`: :func:`write_synthetic_take`, a take folder of a motion
  (read back by :mod:`tracker.io.take`; the layout is documented in docs/formats.md).
- :mod:`tracker.synth.clip`: :func:`synthesise_take`, a motion-capture clip retargeted by IK
  and rendered into a ring of cameras (what ``tracker synth`` runs).
- :mod:`tracker.synth.capsules`: a second renderer, round cones (not the tracker's shapes).
- :mod:`tracker.synth.rigs`: :func:`~tracker.synth.rigs.irregular_rig`, five cameras placed
  unevenly, with lens distortion.
- :mod:`tracker.synth.board_images`: a checkerboard or ChArUco board rendered through a camera
  (the truth of the camera-calibration tests and bench).

May import: L0-L4 (``body``, ``camera``, ``io``, ``ik``).
"""

from tracker.synth.clip import shipped_clip, synthesise_take
from tracker.synth.raycast import PosedCones
from tracker.synth.render import Render, render, render_cones, render_pixels
from tracker.synth.scene import Scene, SynthOptions
from tracker.synth.writer import write_synthetic_take

__all__ = [
    "PosedCones",
    "Render",
    "Scene",
    "SynthOptions",
    "render",
    "render_cones",
    "render_pixels",
    "shipped_clip",
    "synthesise_take",
    "write_synthetic_take",
]
