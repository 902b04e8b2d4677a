"""The take folder: the one reader of a take (layout and frame counting in docs/formats.md).

    take/
      calibration.toml              Pose2Sim / anipose TOML (Rig.save); or one .toml / Qualisys
                                    .qca.txt in calibration/ (tracker.io.take_calibration)
      images/<camera>/000000.png    frames, 0-based, 6 digits (or videos/<camera>.mp4)
      background/<camera>/000000.png  optional frames of the empty scene
      masks/<camera>/000000.png     optional silhouettes (255 = person, 0 = background)
      truth.trc, truth_q.csv        synthetic takes only: ground-truth keypoints and q
      take.json                     metadata: n_frames, rate, cameras, generator options, seed

Camera names are the ``name`` fields of the calibration, in its order. Frames are counted
and decoded by :class:`tracker.io.frames.TakeFrames` (one rule: see its module). Tracking,
synthesis, viewing, benchmarks and tests open a take with :func:`open_take`, which gives the
take's description, its rig at the processing scale and its frame source at that scale.
Synthetic takes are written by :func:`tracker.synth.writer.write_synthetic_take`.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from types import MappingProxyType
from typing import NamedTuple

import numpy as np

from tracker.camera.rig import Rig
from tracker.errors import EvidenceError, FormatError, TrackingError
from tracker.io.camera_match import describe_matches, match_camera_folders
from tracker.io.frames import TakeFrames, check_image_scale
from tracker.io.qcsv import ROOT_Q_NAMES, read_q_csv
from tracker.io.rate import FrameRate, check_rate_option, decide_rate
from tracker.io.sources import ImageFolderSource, camera_folders, camera_source, list_images, read_image
from tracker.io.take_calibration import calibration_path, select_cameras
from tracker.io.trc import Trc, read_trc

#: Version of the take.json layout written here.
TAKE_FORMAT_VERSION = 1
#: Image height (rows) that image_scale="auto" brings every camera down to.
AUTO_MAX_HEIGHT = 600


def frame_name(index: int) -> str:
    """File name of frame ``index`` (0-based): ``000000.png``."""
    return f"{index:06d}.png"


@dataclass(frozen=True, eq=False)
class Take:
    """A take folder, described (frames are decoded by the ``TakeFrames`` of ``open_take``).

    Attributes:
        path: the take folder.
        rig: the calibration (calibration.toml), at the images' full resolution.
        n_frames: number of frames F, the longest camera's (a camera that stopped early is a
            missing view for the frames it lacks: ``tracker.io.frames``, docs/formats.md).
        images: per camera name recorded as images, its ``images/<camera>/`` folder.
        videos: per camera name recorded as a video, the video file.
        masks: per camera name that has ``masks/<camera>/``, that folder.
        background: per camera name that has ``background/<camera>/``, its empty-scene frames.
        metadata: the contents of take.json ({} when absent).
        video_rates: per camera recorded as a video, the frame rate its container states
            (Hz), None when it states none.
        rate_override: the frame rate given to ``open_take`` (``--rate``), Hz, or None.
        folders: per camera whose frames are under another name than its calibration name
            (matched by number or ``--camera-map``: ``tracker.io.camera_match``), that name.
    """

    path: Path
    rig: Rig
    n_frames: int
    images: Mapping[str, Path] = field(default_factory=dict)
    videos: Mapping[str, Path] = field(default_factory=dict)
    masks: Mapping[str, Path] = field(default_factory=dict)
    background: Mapping[str, tuple[Path, ...]] = field(default_factory=dict)
    metadata: Mapping = field(default_factory=dict)
    video_rates: Mapping[str, float | None] = field(default_factory=dict)
    rate_override: float | None = None
    folders: Mapping[str, str] = field(default_factory=dict)

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names, in calibration order."""
        return self.rig.names

    @property
    def has_masks(self) -> bool:
        """True when every camera has masks."""
        return all(name in self.masks for name in self.cameras)

    @property
    def rate(self) -> float:
        """Frame rate in Hz (``frame_rate.hz``)."""
        return self.frame_rate.hz

    @cached_property
    def frame_rate(self) -> FrameRate:
        """The take's frame rate and its source (``tracker.io.rate.decide_rate``), decided on
        first use: take.json's "rate", else ``rate_override`` (``--rate``), else the videos'
        own, else truth.trc's, else 30 Hz with a warning. (take.json and a given rate that
        disagree are refused by ``open_take``.)

        Raises:
            FormatError: videos whose rates differ by more than 0.5 % (names each camera and
                its rate).
        """
        return decide_rate(
            self.path,
            self.metadata.get("rate"),
            self.rate_override,
            self.video_rates,
            self.videos,
            lambda: None if self.truth_keypoints is None else self.truth_keypoints.rate,
            stacklevel=3,  # the caller of the (cached) property
        )

    @cached_property
    def truth_keypoints(self) -> Trc | None:
        """truth.trc (F frames, metres, world Z-up), or None; read on first use."""
        path = self.path / "truth.trc"
        if not path.is_file():
            return None
        trc = read_trc(path)
        if trc.n_frames != self.n_frames:
            raise FormatError(f"{path}: {trc.n_frames} frames, the take has {self.n_frames}")
        return trc

    @cached_property
    def _truth_q(self) -> tuple[np.ndarray, tuple[str, ...]] | None:
        path = self.path / "truth_q.csv"
        if not path.is_file():
            return None
        _, q, names = read_q_csv(path)
        if len(q) != self.n_frames:
            raise FormatError(f"{path}: {len(q)} rows, the take has {self.n_frames} frames")
        if names[: len(ROOT_Q_NAMES)] != ROOT_Q_NAMES:
            raise FormatError(f"{path}: line 1: the header must start with {','.join(ROOT_Q_NAMES)}")
        q.flags.writeable = False
        return q, names

    @property
    def truth_q(self) -> np.ndarray | None:
        """(F, nq) ground-truth configurations from truth_q.csv, or None."""
        return None if self._truth_q is None else self._truth_q[0]

    @property
    def truth_q_names(self) -> tuple[str, ...] | None:
        """The q column names of truth_q.csv, or None."""
        return None if self._truth_q is None else self._truth_q[1]

    def image(self, camera: str, index: int, color: bool = True) -> np.ndarray:
        """Frame ``index`` of one camera at full resolution: (H, W, 3) BGR or (H, W) grey uint8."""
        self._camera(camera)
        source = camera_source(self.path, self.folders.get(camera, camera), color)
        try:
            return source.read(self._index(index))
        finally:
            source.close()

    def mask(self, camera: str, index: int) -> np.ndarray:
        """(H, W) bool silhouette of frame ``index`` (nonzero pixels = person)."""
        self._camera(camera)
        if camera not in self.masks:
            raise EvidenceError(f"{self.path}: camera {camera!r} has no masks/{camera}/ frames")
        return ImageFolderSource(self.masks[camera], color=False).read(self._index(index)) > 0

    def background_frames(self, camera: str, color: bool = True) -> list[np.ndarray]:
        """The empty-scene frames of a camera (an empty list when it has none)."""
        return [read_image(p, color) for p in self.background.get(self._camera(camera), ())]

    def _camera(self, camera: str) -> str:
        if camera not in self.cameras:
            raise EvidenceError(f"{self.path}: no camera {camera!r}; cameras: {', '.join(self.cameras)}")
        return camera

    def _index(self, index: int) -> int:
        if not isinstance(index, (int, np.integer)) or not 0 <= index < self.n_frames:
            raise EvidenceError(
                f"{self.path}: frame {index!r} out of range (the take has {self.n_frames} frames)"
            )
        return int(index)


class OpenTake(NamedTuple):
    """A take opened for processing (:func:`open_take`); close it (or use ``with``) to release
    its video files.

    Attributes:
        take: the take's description (full-resolution calibration, frame count, rate, files).
        rig: the cameras at the processing scale (``take.rig.scaled(scale)``).
        frames: the frame source, images and masks resized to the processing scale.
        scale: the processing scale in (0, 1].
    """

    take: Take
    rig: Rig
    frames: TakeFrames
    scale: float

    def close(self) -> None:
        self.frames.close()

    def __enter__(self) -> OpenTake:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def resolve_image_scale(rig: Rig, setting: float | str) -> float:
    """The processing scale of a rig: ``setting`` in (0, 1], or "auto": the largest of 1, 1/2,
    1/3, ... that brings every image to at most :data:`AUTO_MAX_HEIGHT` rows (an HD take then
    costs about what a VGA one does).

    Raises:
        TrackingError: a setting that is neither "auto" nor a number in (0, 1].
    """
    if setting == "auto":
        tallest = max(cam.height for cam in rig.cameras)
        return 1.0 / max(1, int(np.ceil(tallest / AUTO_MAX_HEIGHT)))
    return check_image_scale(setting, "image_scale", TrackingError)


def open_take(
    path: str | os.PathLike,
    image_scale: float | str = 1.0,
    color: bool = True,
    rate: float | None = None,
    cameras: Sequence[str] | None = None,
    camera_map: Mapping[str, str] | Sequence[tuple[str, str]] | None = None,
) -> OpenTake:
    """Open a take folder: its description, its rig and its frames at one processing scale.

    Args:
        path: the take folder (docs/formats.md).
        image_scale: process the images at this fraction of their size, or "auto"
            (:func:`resolve_image_scale`); the rig is scaled to match.
        color: (H, W, 3) BGR frames; False: (H, W) grey.
        rate: the take's frame rate in Hz (``tracker track --rate``), used before the
            videos' own; None: take.json's, else the videos' (``Take.frame_rate``).
        cameras: use only these calibrated cameras (``tracker track --cameras``), in the
            calibration's order; the others' frames are not read. None: every camera.
        camera_map: calibration name -> frame folder name (``--camera-map``), for cameras whose
            folder neither has their name nor their number (``tracker.io.camera_match``: names
            that differ only by decorations, ``int_cam01_img`` and ``cam01``, are matched by
            number, with one warning that lists the matches).

    Raises:
        OptionError: ``cameras`` names a camera the calibration does not have, or fewer than two;
            ``camera_map`` names a camera or folder the take lacks, or one twice.
        CameraMatchError: two cameras or two folders of one camera number (names them).
        FormatError: no take folder, no calibration (``calibration_path``), take.json is
            malformed or disagrees with the folder or with ``rate`` (each names the file).
        CalibrationError: calibration.toml is malformed (names the file, camera and field).
        MissingCameraFrames: a camera has neither ``images/<camera>/`` nor a video.
        FrameCountMismatch: a camera's masks that do not line up with its frames (cameras
            may differ: the frames a camera lacks at the end are missing views, with a warning).
        TrackingError: a bad image scale or rate.
        EvidenceError: the take has no frames; ImageSizeMismatch /
            ImageReadError for a first frame of the wrong size or that cannot be decoded.
    """
    folder = Path(path)
    calib = calibration_path(folder)
    rig = Rig.load(calib)
    meta_path = folder / "take.json"
    meta = _read_metadata(meta_path) if meta_path.is_file() else {}
    if meta.get("cameras") is not None and tuple(meta["cameras"]) != rig.names:
        raise FormatError(
            f"{meta_path}: cameras {meta['cameras']} disagree with {calib.name} ({list(rig.names)})"
        )
    rate = check_rate_option(rate, meta.get("rate"), meta_path)
    matched, by_number = match_camera_folders(rig.names, camera_folders(folder), camera_map, folder)
    rig, unused = select_cameras(rig, cameras, calib)
    by_number = {c: f for c, f in by_number.items() if c not in unused}
    if by_number:
        warnings.warn(
            f"{folder}: {describe_matches(by_number)} (--camera-map to say otherwise)", stacklevel=1
        )
    scale = resolve_image_scale(rig, image_scale)
    frames = TakeFrames(
        folder, {cam.name: cam.size for cam in rig.cameras}, color=color, scale=scale, unused=unused,
        folders=matched,
    )  # fmt: skip
    try:
        n_frames = len(frames)
        if meta.get("n_frames") is not None and meta["n_frames"] != n_frames:
            raise FormatError(
                f"{meta_path}: n_frames = {meta['n_frames']} but the camera folders hold {n_frames} frames"
            )

        def under(kind: str, n: str) -> Path:  # the folder of camera n's frames, masks, background
            matched_dir = folder / kind / matched.get(n, n)
            return matched_dir if matched_dir.is_dir() or kind == "images" else folder / kind / n

        images = {n: under("images", n) for n in rig.names if under("images", n).is_dir()}
        videos = {n: frames.source(n).path for n in frames.cameras if n not in images}
        masks = {n: under("masks", n) for n in rig.names if frames.has_masks(n)}
        background = {
            n: tuple(list_images(under("background", n)))
            for n in rig.names
            if under("background", n).is_dir()
        }
        take = Take(
            path=folder,
            rig=rig,
            n_frames=n_frames,
            images=MappingProxyType(images),
            videos=MappingProxyType(videos),
            masks=MappingProxyType(masks),
            background=MappingProxyType(background),
            metadata=MappingProxyType(meta),
            video_rates=MappingProxyType({n: frames.source(n).rate for n in videos}),
            rate_override=rate,
            folders=MappingProxyType({n: f for n, f in matched.items() if n in rig.names}),
        )
    except BaseException:
        frames.close()
        raise
    return OpenTake(take, rig if scale == 1.0 else rig.scaled(scale), frames, scale)


def read_take(path: str | os.PathLike) -> Take:
    """Describe a take folder and read its truth files (when present), checking them.

    Raises: as :func:`open_take`, and FormatError when truth.trc or truth_q.csv is malformed
    or disagrees with the frame count (names the file).
    """
    with open_take(path) as opened:
        take = opened.take
    take.truth_keypoints, take.truth_q  # noqa: B018 -- read now: a bad truth file raises here
    return take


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
