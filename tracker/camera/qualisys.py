"""Qualisys calibration files (``*.qca.txt``, XML), as the Pose2Sim demos ship them.

Conversion to this project's cameras (OpenCV, world -> camera, metres):

- intrinsics are stored in sub-pixel units of 1/64 px: ``fx = focalLengthU / 64``,
  ``fy = focalLengthV / 64``, ``cx = centerPointU / 64 - fov_video.left``,
  ``cy = centerPointV / 64 - fov_video.top``;
- distortion ``(k1, k2, p1, p2)`` = ``radialDistortion1, radialDistortion2,
  tangentalDistortion1, tangentalDistortion2`` as written: they are coefficients of the
  normalised image coordinates, which have no pixel unit. (Pose2Sim divides them by 64 too;
  the Pose2Sim demo's own checkerboard calibration of the same cameras gives k1 = -0.031 to
  -0.053 and k2 = 0.01 to 0.15, against -0.046 to -0.048 and 0.137 to 0.140 as written and
  about 1/64 of that divided: tests/camera/test_qualisys.py checks it on real images.)
- image size ``(fov_video.right - fov_video.left + 1, fov_video.bottom - fov_video.top + 1)``;
- ``transform`` gives the camera's position ``x, y, z`` in millimetres and a rotation ``Rq``
  (``r11 ... r33``, rows as written) whose camera axes are Qualisys' (y up, z backward); with
  ``F = diag(1, -1, -1)`` to OpenCV's axes: ``R = F @ Rq``, ``t = F @ (-Rq @ C)``.

Cameras are named by their ``serial`` attribute; inactive cameras (``active="0"``) are skipped.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from tracker.camera.camera import Camera
from tracker.errors import CalibrationError

#: Qualisys stores intrinsics in units of 1/64 pixel.
SUBPIXEL = 64.0
#: Qualisys camera axes -> OpenCV camera axes.
_FLIP = np.diag([1.0, -1.0, -1.0])


def is_qualisys(path: str | os.PathLike) -> bool:
    """True for a file named like a Qualisys calibration (``.qca.txt`` or ``.qca``)."""
    name = Path(path).name.lower()
    return name.endswith(".qca.txt") or name.endswith(".qca")


def _number(path: Path, camera: str, element: ET.Element | None, tag: str, key: str) -> float:
    if element is None:
        raise CalibrationError(f"{path}: camera {camera!r}: no <{tag}> element")
    text = element.get(key)
    if text is None:
        raise CalibrationError(f"{path}: camera {camera!r}: <{tag}> has no attribute {key!r}")
    try:
        value = float(text)
    except ValueError:
        raise CalibrationError(f"{path}: camera {camera!r}: <{tag} {key}={text!r}> is not a number") from None
    if not np.isfinite(value):
        raise CalibrationError(f"{path}: camera {camera!r}: <{tag} {key}> is not finite ({text})")
    return value


def load_qualisys(path: str | os.PathLike) -> list[Camera]:
    """Cameras of a Qualisys ``.qca.txt`` calibration, in file order.

    Raises:
        CalibrationError: naming the file, the camera and the element or attribute, for a file
            that is not Qualisys XML or lacks a field.
    """
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except ET.ParseError as exc:
        raise CalibrationError(f"{path}: not a Qualisys calibration (XML: {exc})") from None
    elements = root.findall("./cameras/camera")
    if not elements:
        raise CalibrationError(f"{path}: no <cameras><camera> element (not a Qualisys calibration?)")
    cameras = []
    for i, el in enumerate(elements):
        name = el.get("serial") or f"cam{i + 1:02d}"
        if el.get("active", "1").strip() == "0":
            continue
        fov = el.find("fov_video")
        left, top = (_number(path, name, fov, "fov_video", k) for k in ("left", "top"))
        right, bottom = (_number(path, name, fov, "fov_video", k) for k in ("right", "bottom"))
        intr = el.find("intrinsic")

        def val(key: str, intr=intr, name=name) -> float:
            return _number(path, name, intr, "intrinsic", key)

        K = np.array(
            [
                [val("focalLengthU") / SUBPIXEL, 0.0, val("centerPointU") / SUBPIXEL - left],
                [0.0, val("focalLengthV") / SUBPIXEL, val("centerPointV") / SUBPIXEL - top],
                [0.0, 0.0, 1.0],
            ]
        )
        keys = ("radialDistortion1", "radialDistortion2", "tangentalDistortion1", "tangentalDistortion2")
        dist = np.array([val(k) for k in keys])  # unitless: not in 1/64 px
        tr = el.find("transform")
        Rq = np.array(
            [[_number(path, name, tr, "transform", f"r{r}{c}") for c in (1, 2, 3)] for r in (1, 2, 3)]
        )
        C = np.array([_number(path, name, tr, "transform", k) for k in ("x", "y", "z")]) / 1000.0
        # Qualisys rotations are written to about 1e-16 but not re-orthonormalised: snap to the
        # nearest rotation so that Camera's check (and a TOML round trip) holds.
        u, _, vt = np.linalg.svd(Rq)
        Rq = u @ vt
        R = _FLIP @ Rq
        t = _FLIP @ (-Rq @ C)
        size = (int(round(right - left + 1)), int(round(bottom - top + 1)))
        try:
            cameras.append(Camera(name, K, dist, R, t, size))
        except CalibrationError as exc:
            raise CalibrationError(f"{path}: {exc}") from None
    if not cameras:
        raise CalibrationError(f"{path}: every camera is inactive")
    return cameras
