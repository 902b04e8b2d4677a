"""Decoding the frames of a take's cameras in step (``TakeFrames``), from the per-camera
sources of ``tracker.io.sources`` (image folders or video files).

Take folder layout (one entry per camera name of the calibration; docs/formats.md):

    <take>/images/<camera>/000000.png ...   frames as images (png, jpg, bmp, tif), or
    <take>/videos/<camera>.mp4              one video per camera (mp4, avi, mov, mkv)
    <take>/background/<camera>/*.png        optional: frames of the empty scene
    <take>/masks/<camera>/000000.png ...    optional: silhouettes, nonzero = person

Counting frames (the one rule, ``tracker.io.sources``, also used by ``tracker.io.take``): a
camera's frames are its numbered files (a gap in the numbering is a frame that camera dropped:
reading it raises an ``ImageReadError`` naming the missing file, ``read_available`` reports it
as a missing view), else its files in name order, else its video's frames. A camera with
fewer frames than the others (one that stopped early) is a missing view for the frames it
lacks, as a frame dropped mid-take is: the take has as many frames as its longest camera, and
one warning names the short camera and its count (a camera without any frame is left out).
So may a camera's masks end before or after its frames, when both are numbered from the same
file number (otherwise they must be as many). Every first frame must decode, and every image
must have the size the calibration gives: otherwise a typed error names the camera and the
file.

Sizes (the one rule, ``TakeFrames._fitted``): a frame, mask or empty-scene frame may be up to
:data:`MAX_SIZE_PADDING` pixels narrower and/or shorter than the calibrated size, as codecs
pad a video to a multiple of 16 (a Qualisys calibration of 1088x1920 for a 1080x1920 video).
It is taken as the top-left part of the calibrated image (pixel coordinates unchanged) and
padded at the right and bottom to the calibrated size by repeating its last column and row,
with one warning per camera; everything downstream sees the calibrated size. Repeating, for
images, adds no edge of its own at the band; for masks it keeps the band person only where
the person runs off the frame, which is the chamfer's convention for a silhouette cut by the
image border (a band of 0 would put a false outline along the frame's edge). Any other size
is an ``ImageSizeMismatch``.
"""

from __future__ import annotations

import warnings
from collections.abc import Collection, Iterator, Mapping
from pathlib import Path

import cv2
import numpy as np

from tracker.errors import (
    EvidenceError,
    FrameCountMismatch,
    ImageReadError,
    ImageSizeMismatch,
    MissingCameraFrames,
    TrackerError,
)
from tracker.io.available import AvailableFrame, CameraFrame
from tracker.io.sources import (
    VIDEO_EXTENSIONS,
    ImageFolderSource,
    VideoSource,
    camera_folders,
    camera_source,
    leave_out_hint,
    list_images,
    read_image,
)
from tracker.util.sizes import check_size

#: Pixels by which a frame may be narrower and/or shorter than its calibrated size (padded at the
#: right/bottom, see the module docstring): codecs round sizes up to a multiple of 16.
MAX_SIZE_PADDING = 16


def check_image_scale(scale, where: str, error: type[TrackerError] = EvidenceError) -> float:
    """An image scale in (0, 1] as a float; ``error`` naming ``where`` otherwise."""
    try:
        value = float(scale)
    except (TypeError, ValueError):
        raise error(f"{where} must be a number in (0, 1] or 'auto', got {scale!r}") from None
    if not (np.isfinite(value) and 0 < value <= 1):
        raise error(f"{where} must be in (0, 1], got {value}")
    return value


class TakeFrames:
    """Every camera of a take, read in step.

    Args:
        take_dir: the take folder (layout in the module docstring).
        sizes: ordered ``{camera_name: (width, height)}`` in pixels, from the calibration; the
            order is the order of ``read``'s result.
        color: True: (H, W, 3) BGR frames; False: (H, W) grey frames.
        scale: frames are returned resized by this factor.
        unused: calibrated cameras left out on purpose: not read, and not warned about.
        folders: per calibrated camera whose frames are under another name (``int_cam01_img``
            -> ``cam01``: ``tracker.io.camera_match``), that name; its masks/ and background/
            are looked up under it too, else under the camera's own name.

    Raises:
        EvidenceError: a camera has neither an image folder nor a video, or frames are missing,
            or fewer than two cameras are left after those without any frame (left out with a
            warning; ``cameras`` lists the others).
        FrameCountMismatch: a camera's masks that do not line up with its frames (cameras
            may differ: the frames a camera lacks at the end are missing views, with a warning).
        ImageSizeMismatch: a camera's first frame or mask is not its calibrated size (nor up
            to MAX_SIZE_PADDING px smaller: padded, module docstring).
        ImageReadError: a camera's first frame cannot be decoded, or its video cannot be
            opened (the message says how to leave it out with ``--cameras``).
    """

    def __init__(
        self,
        take_dir: str | Path,
        sizes: Mapping[str, tuple[int, int]],
        color: bool = True,
        scale: float = 1.0,
        unused: Collection[str] = (),
        folders: Mapping[str, str] | None = None,
    ):
        self.take_dir = Path(take_dir)
        #: calibrated camera -> the name its frames are under, where that differs
        self.folders = dict(folders or {})
        #: cameras of the calibration left out on purpose (``open_take(cameras=...)``): their
        #: frames are not opened and not warned about
        self.unused = frozenset(unused)
        check_image_scale(scale, f"take {take_dir}: image scale")
        #: images, masks and empty-scene frames are returned resized by this factor (cv2.resize,
        #: area for images, nearest for masks), to match ``Camera.scaled(scale)``
        self.scale = float(scale)
        if not self.take_dir.is_dir():
            raise EvidenceError(f"take folder {self.take_dir} does not exist")
        if not sizes:
            raise EvidenceError("sizes must name at least one camera")
        self.sizes = {name: check_size(size, f"camera {name!r}: size") for name, size in sizes.items()}
        self.cameras = tuple(self.sizes)
        self.color = color
        self._sources = {}
        self._masks: dict[str, ImageFolderSource] = {}
        self._padded: set[str] = set()  # cameras warned about a padded size
        try:
            self._validate()
        except Exception:
            self.close()
            raise

    def _validate(self) -> None:
        for name in self.cameras:
            self._sources[name] = self._open(name)
        extra = sorted(
            set(self._camera_folders()) - set(self.cameras) - self.unused - set(self.folders.values())
        )
        if extra:
            warnings.warn(
                f"take {self.take_dir}: camera(s) {', '.join(extra)} have frames but are not in the "
                f"calibration ({', '.join(self.cameras)}): ignored",
                stacklevel=3,
            )
        counts = {name: src.n_frames for name, src in self._sources.items()}
        empty = [name for name, n in counts.items() if n == 0]
        if empty and len(empty) < len(counts):  # a camera that recorded nothing: left out
            kept = [name for name in self.cameras if name not in empty]
            if len(kept) < 2:
                raise EvidenceError(
                    f"take {self.take_dir}: camera(s) {', '.join(empty)} have no frames, which leaves "
                    f"{len(kept)} camera ({', '.join(kept)}); tracking needs at least two"
                )
            warnings.warn(
                f"take {self.take_dir}: camera(s) {', '.join(empty)} have no frames: left out, "
                f"tracking with {', '.join(kept)}",
                stacklevel=3,
            )
            for name in empty:
                self._sources.pop(name).close()
                del self.sizes[name], counts[name]
            self.cameras = tuple(kept)
        # a camera that stopped early (its last frames not written) is a missing view for the
        # frames it lacks, as a frame dropped mid-take is: the take is as long as the longest
        #: per camera, the frames it has (fewer than ``n_frames`` for a camera that stopped early)
        self.frame_counts = dict(counts)
        self.n_frames = max(counts.values())
        short = {name: n for name, n in counts.items() if n < self.n_frames}
        if short and self.n_frames > 0:
            listing = ", ".join(f"{name!r} has {n}" for name, n in short.items())
            warnings.warn(
                f"take {self.take_dir}: camera {listing} of the take's {self.n_frames} frames: "
                "tracked without that view where its frames are missing (flagged "
                f"{', '.join(f'dropped:{name}' for name in short)})",
                stacklevel=3,
            )
        if self.n_frames == 0:
            raise EvidenceError(f"take {self.take_dir} has no frames")
        for name in self.cameras:
            folder = self._folder("masks", name)
            if folder.is_dir():
                masks = ImageFolderSource(folder, color=False)
                # masks numbered as the frames may end before or after them: missing views there
                ends = (
                    masks.first_number is not None and masks.first_number == self._sources[name].first_number
                )
                if masks.n_frames != counts[name] and not (ends and masks.n_frames <= self.n_frames):
                    raise FrameCountMismatch(
                        {name: counts[name], f"{name} masks": masks.n_frames},
                        "frames and masks",
                        [str(self._sources[name].path), str(folder)],
                    )
                self._masks[name] = masks
        for name in self.cameras:  # one decode per camera catches wrong sizes early
            self._checked(name, self._sources[name], 0)
            if name in self._masks:
                self._checked(name, self._masks[name], 0, mask=True)

    def _open(self, name: str) -> ImageFolderSource | VideoSource:
        folder_name = self.folders.get(name, name)
        try:
            source = camera_source(self.take_dir, folder_name, self.color)
        except ImageReadError as exc:  # an empty or broken video: say how to go on without it
            raise ImageReadError(exc.path, f"{exc.detail}; {leave_out_hint(name, self.cameras)}") from None
        if source is not None:
            return source
        folder = self.take_dir / "images" / folder_name
        found = self._camera_folders()
        raise MissingCameraFrames(
            name,
            f"camera {name!r}: neither {folder}/ nor {self.take_dir / 'videos' / folder_name}"
            f"{{{','.join(VIDEO_EXTENSIONS)}}} exists; the calibration names cameras "
            f"{', '.join(self.cameras)}, the take folder has {', '.join(found) or 'no camera'}"
            f" (--camera-map {name}=FOLDER names the folder of a camera)",
        )

    def _camera_folders(self) -> list[str]:
        """Names of the cameras the take folder has frames for (images/ folders, videos)."""
        return camera_folders(self.take_dir)

    def _folder(self, kind: str, name: str) -> Path:
        """``<take>/<kind>/<folder>`` of camera ``name`` (kind: masks, background): under the
        name its frames are under, else under its own."""
        matched = self.take_dir / kind / self.folders.get(name, name)
        return matched if matched.is_dir() else self.take_dir / kind / name

    def _checked(self, name: str, source, index: int, mask: bool = False) -> np.ndarray:
        if index >= source.n_frames:  # a camera (or its masks) stopped before the take's end
            raise ImageReadError(
                source.path,
                f"frame {index} is missing: camera {name!r} has {source.n_frames} "
                f"{'masks' if mask else 'frames'}, the take {self.n_frames}",
            )
        return self._fitted(name, source.read(index), source.file(index), mask)

    def _fitted(self, name: str, image: np.ndarray, path: Path, mask: bool = False) -> np.ndarray:
        """An image, mask or empty-scene frame of camera ``name`` as read from ``path``, checked
        against the calibrated size (padded to it when up to MAX_SIZE_PADDING px smaller) and
        brought to the processing scale: the one place every decoded frame of a take goes
        through."""
        got = (image.shape[1], image.shape[0])
        expected = self.sizes[name]
        if got != expected:
            right, bottom = expected[0] - got[0], expected[1] - got[1]
            if not (0 <= right <= MAX_SIZE_PADDING and 0 <= bottom <= MAX_SIZE_PADDING):
                raise ImageSizeMismatch(name, path, expected, got)
            if name not in self._padded:
                self._padded.add(name)
                warnings.warn(
                    f"camera {name!r}: {path} is {got[0]}x{got[1]} px, the calibration gives "
                    f"{expected[0]}x{expected[1]}: taken as the top-left part of the calibrated "
                    f"image (codec padding) and padded by {right} px at the right and {bottom} px "
                    "at the bottom, repeating its last column and row",
                    stacklevel=4,
                )
            image = cv2.copyMakeBorder(image, 0, bottom, 0, right, cv2.BORDER_REPLICATE)
        return self._scaled(image, mask)

    def _scaled(self, image: np.ndarray, mask: bool = False) -> np.ndarray:
        if self.scale == 1.0:
            return image
        w, h = image.shape[1], image.shape[0]
        size = (max(1, round(w * self.scale)), max(1, round(h * self.scale)))
        return cv2.resize(image, size, interpolation=cv2.INTER_NEAREST if mask else cv2.INTER_AREA)

    def _index(self, index: int) -> int:
        if not isinstance(index, (int, np.integer)) or not 0 <= index < self.n_frames:
            raise EvidenceError(
                f"frame {index!r} is out of range: take {self.take_dir} has {self.n_frames} frames"
            )
        return int(index)

    def __len__(self) -> int:
        return self.n_frames

    def read(self, index: int) -> dict[str, np.ndarray]:
        """Frame ``index`` of every camera: ``{camera: (H, W, 3) BGR or (H, W) grey uint8}``."""
        index = self._index(index)
        return {name: self._checked(name, src, index) for name, src in self._sources.items()}

    def read_available(self, index: int, masks: bool = False) -> AvailableFrame:
        """Frame ``index`` of every camera that has it, for tracking through faults.

        A camera whose frame (or mask, with ``masks``) is missing, cannot be decoded or has
        another size than its calibration gets None and a line in ``problems``, instead of the
        error ``read`` raises: a camera that drops a frame mid-take is a missing view.
        """
        index = self._index(index)
        cameras = {name: self.read_camera_available(name, index, masks) for name in self._sources}
        return AvailableFrame.of(cameras, masks)

    def read_camera_available(self, name: str, index: int, masks: bool = False) -> CameraFrame:
        """Frame ``index`` of camera ``name`` (and its mask, with ``masks``), read tolerantly as
        ``read_available`` reads it. Cameras may be read in parallel (one thread per camera:
        a video is read in frame order by one thread at a time)."""
        index = self._index(index)
        image = mask = problem = None
        try:
            image = self._checked(name, self._sources[name], index)
        except EvidenceError as exc:
            problem = str(exc)
        if masks and name in self._masks:
            try:
                mask = self._checked(name, self._masks[name], index, mask=True)
            except EvidenceError as exc:
                problem = problem or str(exc)
        return CameraFrame(image, mask, masks and name in self._masks, problem)

    def read_camera(self, name: str, index: int) -> np.ndarray:
        """Frame ``index`` of one camera."""
        if name not in self._sources:
            raise EvidenceError(f"camera {name!r} is not in the take; cameras: {self.cameras}")
        return self._checked(name, self._sources[name], self._index(index))

    def __iter__(self) -> Iterator[dict[str, np.ndarray]]:
        for index in range(self.n_frames):
            yield self.read(index)

    def source(self, name: str) -> ImageFolderSource | VideoSource:
        """The frame source of camera ``name`` (its image folder or its video)."""
        return self._sources[name]

    def has_masks(self, name: str) -> bool:
        """True when ``masks/<name>/`` exists."""
        return name in self._masks

    def read_masks(self, index: int) -> dict[str, np.ndarray]:
        """Masks of frame ``index`` for the cameras that have them: ``{camera: (H, W) uint8}``."""
        index = self._index(index)
        return {name: self._checked(name, src, index, mask=True) for name, src in self._masks.items()}

    def background_frames(self, name: str) -> list[np.ndarray]:
        """Frames of the empty scene for camera ``name`` (empty list when there are none)."""
        folder = self._folder("background", name)
        if not folder.is_dir():
            return []
        return [self._fitted(name, read_image(path, self.color), path) for path in list_images(folder)]

    def camera_frames(self, name: str, max_frames: int) -> list[np.ndarray]:
        """Up to ``max_frames`` frames of one camera, evenly spread over the take."""
        n = self.frame_counts.get(name, self.n_frames)  # those it has
        count = min(max(int(max_frames), 1), n)
        picks = np.unique(np.linspace(0, n - 1, count).round().astype(int))
        frames, skipped = [], []
        for i in picks:
            try:
                frames.append(self.read_camera(name, int(i)))
            except EvidenceError as exc:  # a dropped or corrupt frame: the others suffice
                if int(i) == 0:
                    raise
                skipped.append(str(exc))
        if skipped:
            warnings.warn(
                f"camera {name!r}: {len(skipped)} unreadable frame(s) left out of the background "
                f"estimate, first: {skipped[0]}",
                stacklevel=2,
            )
        return frames

    def close(self) -> None:
        """Release the video files."""
        for source in self._sources.values():
            source.close()

    def __enter__(self) -> TakeFrames:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
