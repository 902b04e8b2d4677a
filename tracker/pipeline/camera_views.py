"""The board views of a calibration folder: one image folder or one video per camera, the
board found in each frame (``tracker.camera.board_detection``, on two threads).

    DIR/<camera>/*.jpg|png...   one folder of images per camera (Pose2Sim's int_cam01_img/), or
    DIR/<camera>.mp4|avi|...    one video per camera

A camera's name is its folder's or video's name without Pose2Sim's decorations
(``int_cam01_img`` and ``ext_cam01_img`` -> ``cam01``). Frame ``i`` of every camera is one
instant (the extrinsics pair them by number): images in name order (numbered names by number:
a gap is a frame that camera lacks, counted as ``missing``), video frames in order.
"""

from __future__ import annotations

import re
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tracker.camera.board_detection import MAX_BLUR_PX, BoardView, Rejection, detect_board
from tracker.camera.boards import Board
from tracker.errors import CalibrationError, FormatError
from tracker.io.sources import IMAGE_EXTENSIONS, VIDEO_EXTENSIONS, ImageFolderSource, VideoSource

#: Threads finding boards (OpenCV's detectors release the GIL).
DETECTION_THREADS = 2


def camera_name(folder_or_video: str) -> str:
    """``int_cam01_img`` / ``ext_cam01_img`` / ``cam01.mp4`` -> ``cam01``; other names unchanged."""
    m = re.fullmatch(r"(?:int|ext)_(.+?)(?:_img)?", folder_or_video, flags=re.IGNORECASE)
    return m[1] if m else folder_or_video


@dataclass
class CameraViews:
    """One camera's frames and the board found in them.

    Attributes:
        name: camera name.
        path: its image folder or video.
        size: image ``(width, height)``, pixels.
        n_frames: frames examined.
        views: {frame index: view} of the frames with an accepted board.
        rejected: {frame index: rejection} of the others.
        files: {frame index: file name} (image folders), for the report.
    """

    name: str
    path: Path
    size: tuple[int, int] = (0, 0)
    n_frames: int = 0
    views: dict[int, BoardView] = field(default_factory=dict)
    rejected: dict[int, Rejection] = field(default_factory=dict)
    files: dict[int, str] = field(default_factory=dict)

    def rejection_counts(self) -> dict[str, int]:
        """{reason: count}, e.g. ``{"no board": 2, "blurred": 1}``."""
        return dict(Counter(r.reason for r in self.rejected.values()))

    def summary(self) -> str:
        parts = [f"{n} {why}" for why, n in sorted(self.rejection_counts().items())]
        return f"board in {len(self.views)} of {self.n_frames} frames" + (
            f" (rejected: {', '.join(parts)})" if parts else ""
        )


def camera_sources(folder: Path) -> list[tuple[str, Path]]:
    """(camera name, image folder or video) of a calibration folder, sorted by name.

    Raises:
        FormatError: no such folder, nothing usable in it, or two sources with one name.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise FormatError(f"{folder}: no such folder (expected one image folder or video per camera)")
    found = []
    for p in sorted(folder.iterdir()):
        if p.is_dir() and any(f.suffix.lower() in IMAGE_EXTENSIONS for f in p.iterdir()):
            found.append((camera_name(p.name), p))
        elif p.is_file() and p.suffix.lower() in VIDEO_EXTENSIONS:
            found.append((camera_name(p.stem), p))
    if not found:
        deeper = sorted(
            p.name + "/" for p in folder.iterdir() if p.is_dir() and any(q.is_dir() for q in p.iterdir())
        )
        hint = (
            f" ({', '.join(deeper)} hold folders: pass one of them, e.g. {folder / deeper[0]})"
            if deeper
            else ""
        )
        raise FormatError(
            f"{folder}: no camera found: expected one folder of images ({', '.join(IMAGE_EXTENSIONS)}) "
            f"or one video ({', '.join(VIDEO_EXTENSIONS)}) per camera{hint}"
        )
    names = [n for n, _ in found]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        where = ", ".join(str(p.name) for n, p in found if n in dup)
        raise FormatError(f"{folder}: two sources for camera {dup[0]!r} ({where})")
    return sorted(found)


def _frames(path: Path, max_frames: int | None) -> tuple[object, list[int]]:
    source = ImageFolderSource(path, color=False) if path.is_dir() else VideoSource(path, color=False)
    n = source.n_frames
    if max_frames is None or n <= max_frames:
        return source, list(range(n))
    return source, sorted({int(round(i)) for i in np.linspace(0, n - 1, max_frames)})


def find_boards(
    board: Board,
    name: str,
    path: Path,
    max_frames: int | None = None,
    max_blur_px: float = MAX_BLUR_PX,
) -> CameraViews:
    """The board in one camera's frames (all, or ``max_frames`` evenly spaced ones).

    Raises:
        CalibrationError: images of different sizes within the camera (naming both files).
        ImageReadError: an unreadable image or video.
    """
    source, indices = _frames(path, max_frames)
    out = CameraViews(name, path, n_frames=len(indices))
    first: list = []  # (size, file) of the first frame

    def job(i: int, image: np.ndarray | None = None):
        image = source.read(i) if image is None else image
        return (image.shape[1], image.shape[0]), detect_board(board, image, max_blur_px)

    def collect(i: int, done) -> None:
        size, result = done.result()
        if not first:
            first.append((size, out.files[i]))
        elif size != first[0][0]:
            (w, h), file = first[0]
            raise CalibrationError(
                f"camera {name!r}: images of different sizes in {path}: {file} is {w}x{h}, "
                f"{out.files[i]} is {size[0]}x{size[1]} (width x height)"
            )
        (out.views if isinstance(result, BoardView) else out.rejected)[i] = result

    try:
        with ThreadPoolExecutor(DETECTION_THREADS) as pool:
            pending = []
            for i in indices:
                out.files[i] = source.file(i).name if path.is_dir() else f"{path.name} frame {i}"
                if path.is_dir() and not source.file(i).is_file():  # a gap in numbered names
                    out.rejected[i] = Rejection("missing", f"no {out.files[i]} (a gap in the numbering)")
                    continue
                # image files decode in the threads too; a video decodes in order, here
                pending.append(
                    (i, pool.submit(job, i) if path.is_dir() else pool.submit(job, i, source.read(i)))
                )
                if len(pending) > 2 * DETECTION_THREADS:  # bounded: frames in memory
                    collect(*pending.pop(0))
            for i, done in pending:
                collect(i, done)
    finally:
        source.close()
    out.size = first[0][0] if first else (0, 0)
    return out


def no_board_error(cam: CameraViews) -> CalibrationError:
    """The error for a camera whose frames hold no usable board."""
    return CalibrationError(
        f"camera {cam.name!r}: no usable board in any of the {cam.n_frames} frames of {cam.path} "
        f"({', '.join(f'{n} {why}' for why, n in sorted(cam.rejection_counts().items())) or 'no frames'}); "
        "check the board description (--checkerboard COLSxROWS counts inner corners) and that the whole board is in view"
    )
