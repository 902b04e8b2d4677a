"""The take folder: its layout, the q CSV, and reading any take (layout in docs/formats.md).

    take/
      calibration.toml              Pose2Sim / anipose TOML (Rig.save)
      images/<camera>/000000.png    frames, 0-based, 6 digits (or videos/<camera>.mp4)
      background/<camera>/000000.png  optional frames of the empty scene
      masks/<camera>/000000.png     optional silhouettes (255 = person, 0 = background)
      truth.trc, truth_q.csv        synthetic takes only: ground-truth keypoints and q
      take.json                     metadata: n_frames, rate, cameras, generator options, seed

Camera names are the ``name`` fields of the calibration, in its order. Synthetic takes are
written by :func:`tracker.synth.writer.write_synthetic_take`.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import cv2
import numpy as np

from tracker.body import Body
from tracker.camera import Rig
from tracker.errors import (
    EvidenceError,
    FormatError,
    FrameCountMismatch,
    ImageReadError,
    ImageSizeMismatch,
)
from tracker.io.trc import Trc, read_trc

#: Version of the take.json layout written here.
TAKE_FORMAT_VERSION = 1
#: Names of the root's components in truth_q.csv, before the body's joint names.
ROOT_Q_NAMES = ("root_x", "root_y", "root_z", "root_qx", "root_qy", "root_qz", "root_qw")
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
VIDEO_EXTENSIONS = (".mp4", ".avi", ".mov", ".mkv")


def frame_name(index: int) -> str:
    """File name of frame ``index`` (0-based): ``000000.png``."""
    return f"{index:06d}.png"


def q_names(body: Body) -> tuple[str, ...]:
    """Column names of truth_q.csv: :data:`ROOT_Q_NAMES` then the body's joint names."""
    return ROOT_Q_NAMES + tuple(body.joint_names)


@dataclass(frozen=True, eq=False)
class Take:
    """A take folder, listed (frames are read on demand).

    Attributes:
        path: the take folder.
        rig: the calibration (calibration.toml).
        n_frames: number of frames F, the same for every camera.
        rate: frame rate in Hz from take.json, or None when the take has no take.json.
        images: per camera name, the F frame files in frame order (empty for a camera recorded
            as a video).
        videos: per camera name recorded as a video, the video file.
        masks: per camera name that has ``masks/<camera>/``, its F mask files.
        background: per camera name that has ``background/<camera>/``, its empty-scene frames.
        truth_keypoints: truth.trc (F frames, metres, world Z-up), or None.
        truth_q: (F, nq) ground-truth configurations from truth_q.csv, or None.
        truth_q_names: the column names of truth_q.csv, or None.
        metadata: the contents of take.json ({} when absent).
    """

    path: Path
    rig: Rig
    n_frames: int
    rate: float | None
    images: Mapping[str, tuple[Path, ...]]
    videos: Mapping[str, Path] = field(default_factory=dict)
    masks: Mapping[str, tuple[Path, ...]] = field(default_factory=dict)
    background: Mapping[str, tuple[Path, ...]] = field(default_factory=dict)
    truth_keypoints: Trc | None = None
    truth_q: np.ndarray | None = None
    truth_q_names: tuple[str, ...] | None = None
    metadata: Mapping = field(default_factory=dict)

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names, in calibration order."""
        return self.rig.names

    @property
    def has_masks(self) -> bool:
        """True when every camera has masks."""
        return all(name in self.masks for name in self.cameras)

    def image(self, camera: str, index: int, colour: bool = True) -> np.ndarray:
        """Frame ``index`` of an image-folder camera: (H, W, 3) BGR or (H, W) grey uint8."""
        files = self._files(self.images, camera, "images")
        return _read_image(files[self._index(index)], colour)

    def mask(self, camera: str, index: int) -> np.ndarray:
        """(H, W) bool silhouette of frame ``index`` (nonzero pixels = person)."""
        files = self._files(self.masks, camera, "masks")
        return _read_image(files[self._index(index)], False) > 0

    def background_frames(self, camera: str, colour: bool = True) -> list[np.ndarray]:
        """The empty-scene frames of a camera (an empty list when it has none)."""
        return [_read_image(p, colour) for p in self.background.get(camera, ())]

    def _files(self, table: Mapping, camera: str, what: str) -> tuple[Path, ...]:
        if camera not in self.cameras:
            raise EvidenceError(f"{self.path}: no camera {camera!r}; cameras: {', '.join(self.cameras)}")
        files = table.get(camera)
        if not files:
            raise EvidenceError(f"{self.path}: camera {camera!r} has no {what}/{camera}/ frames")
        return files

    def _index(self, index: int) -> int:
        if not isinstance(index, (int, np.integer)) or not 0 <= index < self.n_frames:
            raise EvidenceError(
                f"{self.path}: frame {index!r} out of range (the take has {self.n_frames} frames)"
            )
        return int(index)


# --- truth_q.csv -------------------------------------------------------------------------------


def write_text(path: Path, text: str) -> None:
    """Write a text file atomically (temporary file, then rename), mode 0644."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def write_q_csv(path: str | os.PathLike, names, qs: np.ndarray) -> None:
    """Write configurations as CSV: a header of component names, one row per frame.

    Floats are written with ``repr`` (shortest text that reads back to the same double).

    Args:
        path: the ``.csv`` file.
        names: the nq column names.
        qs: (F, nq) configurations.
    """
    names = tuple(names)
    qs = np.asarray(qs, float)
    if qs.ndim != 2 or qs.shape[1] != len(names):
        raise FormatError(f"{path}: q of shape {qs.shape}, expected (F, {len(names)})")
    rows = [",".join(names)] + [",".join(repr(float(v)) for v in row) for row in qs]
    write_text(Path(path), "\n".join(rows) + "\n")


def read_q_csv(path: str | os.PathLike) -> tuple[tuple[str, ...], np.ndarray]:
    """Read a CSV of configurations written by :func:`write_q_csv`.

    Returns:
        the column names and the (F, nq) values.

    Raises:
        FormatError: naming the file and line, on a missing header, a short or long row, or a
            cell that is not a finite number.
    """
    try:
        with open(path, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except OSError as e:
        raise FormatError(f"{path}: cannot read ({e.strerror or e})") from None
    if not lines or not lines[0].strip():
        raise FormatError(f"{path}: line 1: expected a header of q component names")
    names = tuple(c.strip() for c in lines[0].split(","))
    if any(not n for n in names) or len(set(names)) != len(names):
        raise FormatError(f"{path}: line 1: empty or duplicate column names in the header")
    rows = []
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != len(names):
            raise FormatError(f"{path}: line {lineno}: {len(cells)} values, expected {len(names)}")
        try:
            row = [float(c) for c in cells]
        except ValueError:
            bad = next(c for c in cells if not _is_float(c))
            raise FormatError(f"{path}: line {lineno}: {bad!r} is not a number") from None
        if not all(math.isfinite(v) for v in row):
            raise FormatError(f"{path}: line {lineno}: non-finite value")
        rows.append(row)
    return names, np.array(rows, float).reshape(len(rows), len(names))


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


# --- reading ----------------------------------------------------------------------------------


def _read_image(path: Path, colour: bool) -> np.ndarray:
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as e:
        raise ImageReadError(path, f"cannot read file ({e.strerror or e})") from None
    image = cv2.imdecode(data, cv2.IMREAD_COLOR if colour else cv2.IMREAD_GRAYSCALE) if data.size else None
    if image is None:
        raise ImageReadError(path, "not a decodable image")
    return image


def list_images(folder: Path) -> tuple[Path, ...]:
    """Image files of a folder in frame order: numerically when every name is a number
    (``000000.png``, ``1.png`` ...), else by name."""
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS]
    if all(p.stem.isdigit() for p in files):
        return tuple(sorted(files, key=lambda p: (int(p.stem), p.name)))
    return tuple(sorted(files))


def _video_frames(path: Path) -> int:
    capture = cv2.VideoCapture(str(path))
    try:
        if not capture.isOpened():
            raise ImageReadError(path, "cannot open video")
        count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    finally:
        capture.release()
    if count <= 0:
        raise ImageReadError(path, "video does not report its frame count")
    return count


def _read_metadata(path: Path) -> dict:
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise FormatError(f"{path}: cannot read ({e.strerror or e})") from None
    except json.JSONDecodeError as e:
        raise FormatError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(meta, dict):
        raise FormatError(f"{path}: expected a JSON object")
    n = meta.get("n_frames")
    if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 0):
        raise FormatError(f"{path}: field 'n_frames' must be a non-negative integer, got {n!r}")
    rate = meta.get("rate")
    if rate is not None and (
        isinstance(rate, bool) or not isinstance(rate, (int, float)) or not math.isfinite(rate) or rate <= 0
    ):
        raise FormatError(f"{path}: field 'rate' must be a positive number of Hz, got {rate!r}")
    cams = meta.get("cameras")
    if cams is not None and (not isinstance(cams, list) or not all(isinstance(c, str) for c in cams)):
        raise FormatError(f"{path}: field 'cameras' must be a list of camera names")
    return meta


def read_take(path: str | os.PathLike, check_sizes: bool = True) -> Take:
    """List a take folder and read its calibration, metadata and truth files.

    Args:
        path: the take folder.
        check_sizes: decode each camera's first frame (and first mask) and compare its size
            with the calibration.

    Returns:
        the Take (frames are listed, not decoded).

    Raises:
        FormatError: the folder or calibration.toml is missing, a camera has neither
            ``images/<camera>/`` nor ``videos/<camera>.<ext>``, take.json or a truth file is
            malformed or disagrees with the folder; each names the file.
        CalibrationError: calibration.toml is malformed (names the file, camera and field).
        FrameCountMismatch: cameras (or a camera's masks) differ in frame count (names the
            folders).
        EvidenceError: the take has no frames; ImageSizeMismatch / ImageReadError for a first
            frame of the wrong size or that cannot be decoded.
    """
    take = Path(path)
    if not take.is_dir():
        raise FormatError(f"{take}: take folder does not exist")
    calib = take / "calibration.toml"
    if not calib.is_file():
        raise FormatError(f"{calib}: missing (a take folder needs its calibration)")
    rig = Rig.load(calib)
    meta_path = take / "take.json"
    meta = _read_metadata(meta_path) if meta_path.is_file() else {}
    if meta.get("cameras") is not None and tuple(meta["cameras"]) != rig.names:
        raise FormatError(
            f"{meta_path}: cameras {meta['cameras']} disagree with {calib.name} ({list(rig.names)})"
        )

    images: dict[str, tuple[Path, ...]] = {}
    videos: dict[str, Path] = {}
    counts: dict[str, int] = {}
    for name in rig.names:
        folder = take / "images" / name
        if folder.is_dir():
            images[name] = list_images(folder)
            counts[f"images/{name}"] = len(images[name])
            continue
        video = next(
            (
                take / "videos" / f"{name}{ext}"
                for ext in VIDEO_EXTENSIONS
                if (take / "videos" / f"{name}{ext}").is_file()
            ),
            None,
        )
        if video is None:
            raise FormatError(
                f"{take}: camera {name!r} (from {calib.name}) has no frames: expected folder "
                f"images/{name}/ or a video videos/{name}{{{','.join(VIDEO_EXTENSIONS)}}}"
            )
        videos[name] = video
        images[name] = ()
        counts[f"videos/{video.name}"] = _video_frames(video)
    if len(set(counts.values())) > 1:
        raise FrameCountMismatch({f"{take}/{k}": n for k, n in counts.items()}, "frames")
    n_frames = next(iter(counts.values()))
    if n_frames == 0:
        raise EvidenceError(f"{take}: the take has no frames (images/<camera>/ folders are empty)")
    if meta.get("n_frames") is not None and meta["n_frames"] != n_frames:
        raise FormatError(
            f"{meta_path}: n_frames = {meta['n_frames']} but the camera folders hold {n_frames} frames"
        )

    masks: dict[str, tuple[Path, ...]] = {}
    background: dict[str, tuple[Path, ...]] = {}
    for name in rig.names:
        folder = take / "masks" / name
        if folder.is_dir():
            masks[name] = list_images(folder)
            if len(masks[name]) != n_frames:
                raise FrameCountMismatch(
                    {f"{take}/images/{name}": n_frames, f"{take}/masks/{name}": len(masks[name])},
                    "frames and masks",
                )
        folder = take / "background" / name
        if folder.is_dir():
            background[name] = list_images(folder)

    if check_sizes:
        for cam in rig:
            for table in (images, masks, background):
                files = table.get(cam.name)
                if files:
                    image = _read_image(files[0], False)
                    got = (image.shape[1], image.shape[0])
                    if got != cam.size:
                        raise ImageSizeMismatch(cam.name, files[0], cam.size, got)

    truth_kp = None
    trc_path = take / "truth.trc"
    if trc_path.is_file():
        truth_kp = read_trc(trc_path)
        if truth_kp.n_frames != n_frames:
            raise FormatError(f"{trc_path}: {truth_kp.n_frames} frames, the take has {n_frames}")
    truth_q = q_cols = None
    q_path = take / "truth_q.csv"
    if q_path.is_file():
        q_cols, truth_q = read_q_csv(q_path)
        if len(truth_q) != n_frames:
            raise FormatError(f"{q_path}: {len(truth_q)} rows, the take has {n_frames} frames")
        if q_cols[: len(ROOT_Q_NAMES)] != ROOT_Q_NAMES:
            raise FormatError(f"{q_path}: line 1: the header must start with {','.join(ROOT_Q_NAMES)}")
        truth_q.flags.writeable = False

    rate = meta.get("rate")
    if rate is None and truth_kp is not None:
        rate = truth_kp.rate
    return Take(
        path=take,
        rig=rig,
        n_frames=n_frames,
        rate=None if rate is None else float(rate),
        images=MappingProxyType(images),
        videos=MappingProxyType(videos),
        masks=MappingProxyType(masks),
        background=MappingProxyType(background),
        truth_keypoints=truth_kp,
        truth_q=truth_q,
        truth_q_names=q_cols,
        metadata=MappingProxyType(meta),
    )
