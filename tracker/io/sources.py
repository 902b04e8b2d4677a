"""The frames of one camera: an image folder or a video file (``camera_source``), and the
decoding of one image file.

    <take>/images/<camera>/000000.png ...   frames as images (png, jpg, bmp, tif), or
    <take>/videos/<camera>.mp4              one video per camera (mp4, avi, mov, mkv)

Counting one camera's frames (the one rule): when every file name of a folder is a number,
frame i is the file numbered (first number + i) and the folder holds (last - first + 1)
frames; a gap in the numbering is a frame that camera dropped: reading it raises an
``ImageReadError`` naming the missing file. Otherwise the files, in name order, are the
frames. A video holds the frames its container reports. ``tracker.io.frames.TakeFrames``
reads every camera of a take in step through these sources.
"""

from __future__ import annotations

import os
import zlib
from pathlib import Path

import cv2
import numpy as np

from tracker.errors import ImageReadError

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
VIDEO_EXTENSIONS = (".mp4", ".avi", ".mov", ".mkv")


def read_image(path: str | Path, color: bool = True) -> np.ndarray:
    """Decode one image file.

    Args:
        path: the file.
        color: True: (H, W, 3) BGR uint8; False: (H, W) grey uint8.

    Raises:
        ImageReadError: the file is missing, unreadable or not a decodable image.
    """
    path = Path(path)
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise ImageReadError(path, f"cannot read file ({exc.strerror or exc})") from None
    image = None
    damage = _png_damage(data)
    if damage is not None:  # before libpng sees it: libpng would print its own line on fd 2
        raise ImageReadError(path, f"not a decodable image ({damage})")
    if data.size:
        image = cv2.imdecode(data, cv2.IMREAD_COLOR if color else cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise ImageReadError(path, "not a decodable image (corrupt, truncated or wrong format)")
    return image


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_damage(data: np.ndarray) -> str | None:
    """What is wrong with a PNG's critical chunks (a CRC error), or None (a sound PNG, or not a
    PNG at all: the decoder decides). libpng reports a bad critical chunk by printing
    ``libpng error: IDAT: CRC error`` straight to the process's stderr, which no OpenCV or
    Python setting reaches; checking the CRCs first (zlib, about 1 GB/s) keeps that line off the
    terminal and names the chunk. A file cut short is left to the decoder (it fails quietly)."""
    buf = memoryview(data).cast("B")
    if bytes(buf[:8]) != _PNG_SIGNATURE:
        return None
    pos = 8
    while pos + 12 <= len(buf):
        length = int.from_bytes(buf[pos : pos + 4], "big")
        end = pos + 12 + length
        if end > len(buf):
            return None
        kind = bytes(buf[pos + 4 : pos + 8])
        critical = kind[:1].isupper()  # ancillary chunks: libpng warns and decodes anyway
        if critical and zlib.crc32(buf[pos + 4 : end - 4]) != int.from_bytes(buf[end - 4 : end], "big"):
            return f"corrupt PNG: CRC error in its {kind.decode('latin-1')} chunk"
        if kind == b"IEND":
            return None
        pos = end
    return None


def list_images(folder: Path) -> list[Path]:
    """Image files of a folder in frame order (numeric names numerically)."""
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS]
    if all(p.stem.isdigit() for p in files):
        return sorted(files, key=lambda p: (int(p.stem), p.name))
    return sorted(files)


class ImageFolderSource:
    """The frames of one camera as image files.

    With numeric names, frame i is the file numbered ``first + i`` (a gap is a dropped frame);
    otherwise the files in name order.
    """

    def __init__(self, folder: Path, color: bool = True):
        self.path = folder
        files = list_images(folder)
        # file names, not Paths: ~60 against ~390 bytes a frame, which a long take feels
        self._names = [p.name for p in files]
        self.color = color
        self._by_number: dict[int, str] | None = None
        if files and all(p.stem.isdigit() for p in files):
            numbers = [int(p.stem) for p in files]
            self._first = numbers[0]
            self._by_number = dict(zip(numbers, self._names, strict=True))
            self._count = numbers[-1] - numbers[0] + 1
            self._width = len(files[0].stem)
            self._suffix = files[0].suffix
        else:
            self._count = len(files)

    @property
    def files(self) -> list[Path]:
        """The image files, in frame order."""
        return [self.path / name for name in self._names]

    @property
    def n_frames(self) -> int:
        return self._count

    @property
    def missing(self) -> int:
        """Frames absent from the numbering (dropped)."""
        return self._count - len(self._names)

    @property
    def first_number(self) -> int | None:
        """The number of frame 0's file; None for files taken in name order."""
        return None if self._by_number is None else self._first

    def file(self, index: int) -> Path:
        if self._by_number is None:
            return self.path / self._names[index]
        number = self._first + index
        return self.path / self._by_number.get(number, f"{number:0{self._width}d}{self._suffix}")

    def read(self, index: int) -> np.ndarray:
        path = self.file(index)
        if self._by_number is not None and (self._first + index) not in self._by_number:
            raise ImageReadError(path, f"frame {index} is missing (a gap in the numbering of {self.path}/)")
        return read_image(path, self.color)

    def close(self) -> None:
        pass


#: A video read jumping forward by at most this many frames decodes them instead of seeking.
SKIP_BY_DECODING = 30


class VideoSource:
    """The frames of one camera as a video file, read sequentially (seeking only on a jump).

    Raises:
        ImageReadError: the file is empty ("0 bytes (an empty file)"), cannot be read, or is
            not a video OpenCV's FFmpeg can open (corrupt or truncated: an mp4 cut short has
            no index, FFmpeg's "moov atom not found"). FFmpeg's own log lines stay off the
            terminal (:func:`quiet_ffmpeg`).
    """

    def __init__(self, path: Path, color: bool = True):
        self.path = path
        self.color = color
        try:
            with open(path, "rb") as f:
                size = f.seek(0, os.SEEK_END)
        except OSError as exc:
            raise ImageReadError(path, f"cannot read file ({exc.strerror or exc})") from None
        if size == 0:
            raise ImageReadError(path, "0 bytes (an empty file)")
        quiet_ffmpeg()
        self._capture = cv2.VideoCapture(str(path))
        if not self._capture.isOpened():
            raise ImageReadError(path, f"not a readable video ({size} bytes: corrupt or truncated)")
        count = int(self._capture.get(cv2.CAP_PROP_FRAME_COUNT))
        if count <= 0:  # some containers do not store it: count by decoding
            count = 0
            while self._capture.grab():
                count += 1
            self._capture.set(cv2.CAP_PROP_POS_FRAMES, 0)
        self._count = count
        self._next = 0
        fps = float(self._capture.get(cv2.CAP_PROP_FPS))
        #: frames per second the container states (CAP_PROP_FPS), None when it states none (0, NaN)
        self.rate: float | None = fps if np.isfinite(fps) and fps > 0 else None
        #: a video's frames are numbered from 0 (``ImageFolderSource.first_number``)
        self.first_number = 0

    @property
    def n_frames(self) -> int:
        return self._count

    def file(self, index: int) -> Path:
        return self.path

    def read(self, index: int) -> np.ndarray:
        if self._next < index <= self._next + SKIP_BY_DECODING:
            # a short jump forward: decoding the frames between is cheaper than a seek, which
            # decodes from the last key frame anyway (and some containers seek inexactly)
            while self._next < index and self._capture.grab():
                self._next += 1
        if index != self._next:
            self._capture.set(cv2.CAP_PROP_POS_FRAMES, index)
        ok, image = self._capture.read()
        if not ok or image is None:
            self._next = -1
            raise ImageReadError(self.path, f"cannot decode frame {index} of {self._count}")
        self._next = index + 1
        if not self.color and image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        return image

    def close(self) -> None:
        self._capture.release()


def quiet_ffmpeg() -> None:
    """Keep FFmpeg's log lines ("moov atom not found", "error while decoding MB ...") off the
    terminal: OpenCV's FFmpeg backend prints them to stderr at FFmpeg's error level unless
    ``OPENCV_FFMPEG_LOGLEVEL`` says otherwise when the backend starts (the process's first
    ``cv2.VideoCapture``), so it is set (to -8, FFmpeg's quiet) before the first one. A value the
    user set wins (``OPENCV_FFMPEG_LOGLEVEL=24`` shows FFmpeg's warnings again). The errors
    themselves reach the user as ``ImageReadError`` naming the file."""
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")


def leave_out_hint(name: str, cameras) -> str:
    """What to do about camera ``name``'s unusable video, the take's cameras being ``cameras``:
    ``pass --cameras cam0,cam1 to leave cam2 out`` (or replace it, when two would not remain)."""
    others = [c for c in cameras if c != name]
    if len(others) >= 2:
        return f"pass --cameras {','.join(others)} to leave {name} out"
    return f"replace it (tracking needs two cameras; without it only {', '.join(others) or 'none'} is left)"


def camera_folders(take_dir: Path) -> list[str]:
    """The names a take folder has frames under: its ``images/<name>/`` folders and its
    ``videos/<name>.<ext>`` files, sorted."""
    take_dir = Path(take_dir)
    images = {p.name for p in (take_dir / "images").glob("*") if p.is_dir()}
    videos = {p.stem for p in (take_dir / "videos").glob("*") if p.suffix.lower() in VIDEO_EXTENSIONS}
    return sorted(images | videos)


def camera_source(take_dir: Path, name: str, color: bool = True) -> ImageFolderSource | VideoSource | None:
    """The frames of camera ``name``: ``images/<name>/``, else ``videos/<name>.<ext>``, else None.
    ``name`` is the folder's name (``TakeFrames`` passes a calibrated camera's matched folder:
    ``tracker.io.camera_match``)."""
    folder = Path(take_dir) / "images" / name
    if folder.is_dir():
        return ImageFolderSource(folder, color)
    for ext in VIDEO_EXTENSIONS:
        path = Path(take_dir) / "videos" / f"{name}{ext}"
        if path.is_file():
            return VideoSource(path, color)
    return None
