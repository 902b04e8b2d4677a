"""Visualisation: meshcat viewer, image overlays, plots (optional extra ``viz``).

``import viz`` imports nothing heavy; each name is loaded on first use:

- :class:`Viewer` (``viz.viewer``, needs meshcat): the body, cameras, grid and motion in meshcat.
- :func:`overlay_images`, :func:`draw_contours`, :func:`contact_sheet`, :func:`write_video`
  (``viz.overlay``, OpenCV): predicted contours on the camera images.
- :func:`plot_run` (``viz.plots``, needs matplotlib): per-frame RMS, iterations, MPJPE.
- :func:`load_result` (``viz.result``): a result folder with its body, cameras and take.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "Viewer": "viz.viewer",
    "draw_contours": "viz.overlay",
    "overlay_images": "viz.overlay",
    "contact_sheet": "viz.overlay",
    "write_video": "viz.overlay",
    "plot_run": "viz.plots",
    "load_result": "viz.result",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'viz' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return __all__
