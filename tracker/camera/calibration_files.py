"""Calibration files: Pose2Sim / anipose TOML and OpenCV YAML (EasyMocap).

``Rig.load`` and ``Rig.save`` call these. Translations are in metres, rotations are
Rodrigues vectors (world -> camera); every error names the file, the camera and the field.
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np

from tracker.camera.camera import Camera, SizeArg
from tracker.camera.qualisys import is_qualisys, load_qualisys
from tracker.errors import CalibrationError
from tracker.util.atomic import write_text_atomic

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def load_cameras(path: str | os.PathLike, size: SizeArg = None) -> list[Camera]:
    """Cameras of a ``.toml`` file, a Qualisys ``.qca.txt``, or an EasyMocap folder / ``intri.yml``
    / ``extri.yml``.

    Args:
        path: the file or folder.
        size: image size(s) for the formats that store none (``Rig.load``).
    """
    p = Path(path)
    if is_qualisys(p):
        return load_qualisys(p)
    if p.is_dir() or p.suffix.lower() in (".yml", ".yaml"):
        return _load_easymocap(p, size)
    return _load_toml(p)


def save_toml(cameras, path: str | os.PathLike) -> None:
    """Write cameras as a Pose2Sim/anipose TOML file (atomically; floats as ``repr``)."""
    lines = []
    for c in cameras:
        if c.name.lower() == "metadata":
            raise CalibrationError(f"{path}: a camera named {c.name!r} clashes with [metadata]")
        dist = c.dist if c.dist[4] != 0 else c.dist[:4]
        lines += [
            f"[{_toml_key(c.name)}]",
            f"name = {_toml_str(c.name)}",
            f"size = [{c.size[0]}, {c.size[1]}]",
            f"matrix = [{', '.join(_toml_list(row) for row in c.K)}]",
            f"distortions = {_toml_list(dist)}",
            f"rotation = {_toml_list(c.rvec)}",
            f"translation = {_toml_list(c.t)}",
            "fisheye = false",
            "",
        ]
    lines += ["[metadata]", "adjusted = false", "error = 0.0", ""]
    p = Path(path)
    write_text_atomic(p, "\n".join(lines))


# --- TOML (Pose2Sim / anipose) ---------------------------------------------------------------

_TOML_FIELDS = {
    "K": "matrix",
    "dist": "distortions",
    "rvec": "rotation",
    "R": "rotation",
    "t": "translation",
    "size": "size",
}


def _toml_str(s: str) -> str:
    def esc(ch: str) -> str:
        if ch in '"\\':
            return "\\" + ch
        return f"\\u{ord(ch):04X}" if ord(ch) < 0x20 or ord(ch) == 0x7F else ch

    return '"' + "".join(esc(ch) for ch in s) + '"'


def _toml_key(s: str) -> str:
    return s if re.fullmatch(r"[A-Za-z0-9_-]+", s) else _toml_str(s)


def _toml_list(values) -> str:
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def _load_toml(path: Path) -> list[Camera]:
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as e:
        raise CalibrationError(f"{path}: cannot read calibration file ({e})") from None
    except tomllib.TOMLDecodeError as e:
        raise CalibrationError(f"{path}: not a valid TOML file ({e})") from None
    cams = []
    for key, table in data.items():
        if key.lower() == "metadata" or not isinstance(table, dict):
            continue
        where = f"{path}: camera table [{key}]"
        missing = [k for k in _TOML_FIELDS.values() if k not in table]
        if missing:
            raise CalibrationError(f"{where}: missing field {missing[0]!r}")
        if table.get("fisheye", False) is not False:
            raise CalibrationError(
                f"{where}: fisheye = {str(table['fisheye']).lower()} is not supported "
                "(pinhole with OpenCV distortion only)"
            )
        name, rot = str(table.get("name", key)), table["rotation"]
        try:
            args = (name, table["matrix"], table["distortions"])
            if np.shape(rot) == (3, 3):  # a rotation matrix instead of a Rodrigues vector
                cam = Camera(*args, rot, table["translation"], table["size"])
            else:
                cam = Camera.from_rvec(*args, rot, table["translation"], table["size"])
        except CalibrationError as e:
            fname = _TOML_FIELDS.get(getattr(e, "field", ""), getattr(e, "field", "?"))
            raise CalibrationError(f"{where}: field {fname!r}: {getattr(e, 'detail', e)}") from None
        cams.append(cam)
    if not cams:
        raise CalibrationError(f"{path}: no camera table found")
    return cams


# --- OpenCV YAML (EasyMocap) -----------------------------------------------------------------


def _open_storage(path: Path) -> cv2.FileStorage:
    if not path.is_file():
        raise CalibrationError(f"{path}: calibration file not found")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as e:  # OpenCV reports YAML parse errors as SystemError
        raise CalibrationError(f"{path}: not a readable OpenCV YAML file ({e})") from None
    if not fs.isOpened():
        raise CalibrationError(f"{path}: not a readable OpenCV YAML file")
    return fs


def _node_mat(fs: cv2.FileStorage, path: Path, key: str, required: bool = True):
    node = fs.getNode(key)
    if node.empty():
        if required:
            raise CalibrationError(f"{path}: missing field {key!r}")
        return None
    mat = node.mat() if node.isMap() else None
    if mat is None:
        raise CalibrationError(f"{path}: field {key!r} is not an OpenCV matrix")
    return mat


def _load_easymocap(path: Path, size: SizeArg) -> list[Camera]:
    folder, intri = (path, path / "intri.yml") if path.is_dir() else (path.parent, path)
    if path.is_dir() and not intri.exists() and (folder / "intri.yaml").exists():
        intri = folder / "intri.yaml"
    if intri.name.startswith("extri"):  # given the extrinsics file: its sibling has the names
        intri = folder / intri.name.replace("extri", "intri", 1)
    extri = folder / intri.name.replace("intri", "extri", 1)
    fs_i, fs_e = _open_storage(intri), _open_storage(extri)
    node = fs_i.getNode("names")
    if node.empty() or not node.isSeq():
        raise CalibrationError(f"{intri}: missing field 'names' (a list of camera names)")
    names = [
        node.at(i).string() if node.at(i).isString() else str(int(node.at(i).real()))
        for i in range(node.size())
    ]
    cams = []
    for name in names:
        K = _node_mat(fs_i, intri, f"K_{name}")
        dist = _node_mat(fs_i, intri, f"dist_{name}", required=False)
        if dist is None:
            dist = _node_mat(fs_i, intri, f"D_{name}")
        rvec = _node_mat(fs_e, extri, f"R_{name}", required=False)
        R = _node_mat(fs_e, extri, f"Rot_{name}", required=rvec is None)
        T = _node_mat(fs_e, extri, f"T_{name}")
        wh = size.get(name) if isinstance(size, Mapping) else size
        if wh is None:
            W, H = fs_i.getNode(f"W_{name}"), fs_i.getNode(f"H_{name}")
            if W.empty() or H.empty():
                raise CalibrationError(
                    f"{intri}: no image size for camera {name!r} (EasyMocap files store none): "
                    f"pass size=(width, height) or size={{{name!r}: (width, height)}} to "
                    f"Rig.load, or add W_{name} and H_{name} to the file"
                )
            wh = (W.real(), H.real())
        try:
            if rvec is not None:
                cam = Camera.from_rvec(name, K, dist, rvec, T, wh)
            else:
                cam = Camera(name, K, dist, R, T, wh)
        except CalibrationError as e:
            fname = getattr(e, "field", "?")
            key = {"K": "K", "dist": "dist", "rvec": "R", "R": "Rot", "t": "T"}.get(fname)
            culprit = f"field '{key}_{name}'" if key else f"camera {name!r} {fname}"
            file = intri if fname in ("K", "dist", "size") else extri
            raise CalibrationError(f"{file}: {culprit}: {getattr(e, 'detail', e)}") from None
        cams.append(cam)
    return cams
