"""C3D marker files, the format biomechanics labs exchange markers in (via ezc3d).

``write_c3d(path, names, points, rate, first_frame=0, up="z")``: one 3-D point per marker and
frame, millimetres (the labs' habit; C3D stores float32, so ~0.1 um at a few metres), world
Z-up like ours by default (``up="y"``: Pose2Sim's Y-up axes, ``tracker.io.axes``). POINT:RATE
is the frame rate, POINT:LABELS the marker names, the header's first frame the result's first
frame number. Missing markers (NaN) are written as C3D's invalid points (residual -1).
``read_c3d(path)`` reads one back into the library's metres and Z-up world.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from tracker.errors import FormatError
from tracker.io.axes import from_y_up, to_y_up


class C3dMarkers(NamedTuple):
    """Markers read from a C3D file.

    Attributes:
        names: the K marker labels.
        points: (F, K, 3) metres, Z-up world; NaN where a point is invalid.
        rate: frames per second.
        first_frame: the header's first frame number.
    """

    names: tuple[str, ...]
    points: np.ndarray
    rate: float
    first_frame: int


def _ezc3d():
    try:
        import ezc3d
    except ImportError:
        raise FormatError("C3D needs ezc3d: pip install ezc3d") from None
    return ezc3d


def write_c3d(
    path: str | os.PathLike,
    names,
    points: np.ndarray,
    rate: float,
    *,
    first_frame: int = 0,
    up: str = "z",
) -> Path:
    """Write markers as a C3D file.

    Args:
        path: the .c3d file.
        names: the K marker names.
        points: (F, K, 3) metres, Z-up world; NaN for a missing marker.
        rate: frame rate, Hz.
        first_frame: the frame number of the first row.
        up: "z" (default, our world) or "y" (Pose2Sim's Y-up axes).

    Returns:
        the path written.
    """
    names = tuple(str(n) for n in names)
    P = np.asarray(points, float)
    if P.ndim != 3 or P.shape[1:] != (len(names), 3):
        raise FormatError(f"{path}: points of shape {P.shape}, expected (F, {len(names)}, 3)")
    if not (np.isfinite(rate) and rate > 0):
        raise FormatError(f"{path}: rate must be a positive number of Hz, got {rate!r}")
    if up not in ("z", "y"):
        raise ValueError(f"up must be 'z' or 'y', got {up!r}")
    if up == "y":
        P = to_y_up(P)
    ezc3d = _ezc3d()
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [float(rate)]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = names
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    data = np.ones((4, len(names), len(P)))
    data[:3] = np.transpose(P * 1000.0, (2, 1, 0))
    c3d["data"]["points"] = data
    c3d["header"]["points"]["first_frame"] = int(first_frame)
    path = Path(path)
    c3d.write(str(path))
    return path


def read_c3d(path: str | os.PathLike, *, up: str = "z") -> C3dMarkers:
    """Read the 3-D points of a C3D file (any POINT:UNITS of m, cm, mm) into metres, Z-up.

    Raises:
        FormatError: naming the file: unreadable, or units it does not know.
    """
    ezc3d = _ezc3d()
    try:
        c3d = ezc3d.c3d(str(path))
    except (RuntimeError, OSError) as exc:
        raise FormatError(f"{path}: cannot read as C3D ({exc})") from None
    point = c3d["parameters"]["POINT"]
    units = point["UNITS"]["value"][0].strip().lower() if point["UNITS"]["value"] else "mm"
    scale = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}.get(units)
    if scale is None:
        raise FormatError(f"{path}: POINT:UNITS {units!r}, expected mm, cm or m")
    data = np.asarray(c3d["data"]["points"], float)
    P = np.transpose(data[:3], (2, 1, 0)) * scale
    residuals = np.asarray(c3d["data"]["meta_points"]["residuals"], float)  # (1, K, F)
    P[(residuals[0] < 0).T] = np.nan
    if up == "y":
        P = from_y_up(P)
    names = tuple(point["LABELS"]["value"])
    return C3dMarkers(names, P, float(point["RATE"]["value"][0]), int(c3d["header"]["points"]["first_frame"]))
