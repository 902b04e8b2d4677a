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
    if data.size:
        image = cv2.imdecode(data, cv2.IMREAD_COLOR if color else cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise ImageReadError(path, "not a decodable image (corrupt, truncated or wrong format)")
    return image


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
        self.files = list_images(folder)
        self.color = color
        self._by_number: dict[int, Path] | None = None
        if self.files and all(p.stem.isdigit() for p in self.files):
            numbers = [int(p.stem) for p in self.files]
            self._first = numbers[0]
            self._by_number = dict(zip(numbers, self.files, strict=True))
            self._count = numbers[-1] - numbers[0] + 1
            self._width = len(self.files[0].stem)
            self._suffix = self.files[0].suffix
        else:
            self._count = len(self.files)

    @property
    def n_frames(self) -> int:
        return self._count

    @property
    def missing(self) -> int:
        """Frames absent from the numbering (dropped)."""
        return self._count - len(self.files)

    def file(self, index: int) -> Path:
        if self._by_number is None:
            return self.files[index]
        number = self._first + index
        return self._by_number.get(number, self.path / f"{number:0{self._width}d}{self._suffix}")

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
    """The frames of one camera as a video file, read sequentially (seeking only on a jump)."""

    def __init__(self, path: Path, color: bool = True):
        self.path = path
        self.color = color
        self._capture = cv2.VideoCapture(str(path))
        if not self._capture.isOpened():
            raise ImageReadError(path, "cannot open video")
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


def camera_source(take_dir: Path, name: str, color: bool = True) -> ImageFolderSource | VideoSource | None:
    """The frames of camera ``name``: ``images/<name>/``, else ``videos/<name>.<ext>``, else None."""
    folder = Path(take_dir) / "images" / name
    if folder.is_dir():
        return ImageFolderSource(folder, color)
    for ext in VIDEO_EXTENSIONS:
        path = Path(take_dir) / "videos" / f"{name}{ext}"
        if path.is_file():
            return VideoSource(path, color)
    return None
