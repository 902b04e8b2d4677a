"""Typed errors of the tracker library.

Every error raised on bad user input comes from this module and its message
names the culprit: the file, the camera, the link, the frame or the field, and
what was expected. Library code never uses ``assert`` to check user input.
"""

from __future__ import annotations


class TrackerError(Exception):
    """Base class of all errors raised by the tracker library on bad input."""


class ModelError(TrackerError):
    """The body model (URDF) is malformed: missing cone, missing limit, bad value."""


class CalibrationError(TrackerError):
    """A calibration file or camera description is malformed."""


class FormatError(TrackerError):
    """A data file (TRC, CSV, .mot, take folder) is malformed."""


class EvidenceError(TrackerError):
    """Image evidence is inconsistent: frame counts, sizes, unreadable images."""


class TrackingError(TrackerError):
    """The tracker cannot proceed (bad initialisation, missing markers, ...)."""


class FrameNotFound(ModelError):
    """A frame name is not in the body model.

    Args:
        name: the requested frame name.
        frames: the valid frame names.
    """

    def __init__(self, name: str, frames: list[str]):
        self.name = name
        self.frames = list(frames)
        super().__init__(f"frame {name!r} not found; valid frames: {', '.join(self.frames)}")


class ImageReadError(EvidenceError):
    """An image or video file cannot be read or decoded.

    Args:
        path: the file that failed.
        detail: what went wrong (missing, not decodable, frame beyond the end, ...).
    """

    def __init__(self, path: str, detail: str):
        self.path = str(path)
        self.detail = detail
        super().__init__(f"{self.path}: {detail}")


class ImageSizeMismatch(EvidenceError):
    """An image does not have the size the calibration gives for its camera.

    Args:
        camera: the camera name.
        path: the offending file.
        expected: (width, height) in pixels from the calibration.
        got: (width, height) in pixels of the image.
    """

    def __init__(self, camera: str, path: str, expected: tuple[int, int], got: tuple[int, int]):
        self.camera = camera
        self.path = str(path)
        self.expected = tuple(expected)
        self.got = tuple(got)
        super().__init__(
            f"camera {camera!r}: {self.path} is {got[0]}x{got[1]} px, "
            f"calibration expects {expected[0]}x{expected[1]} (width x height)"
        )


class FrameCountMismatch(EvidenceError):
    """The cameras (or a camera's masks) of a take do not have the same number of frames.

    Args:
        counts: frame count per source, e.g. ``{"cam1": 100, "cam2": 98}``.
        what: what is counted ("frames", "masks").
        folders: the folders or files counted, named in the message.
    """

    def __init__(self, counts: dict[str, int], what: str = "frames", folders: list[str] | None = None):
        self.counts = dict(counts)
        listing = ", ".join(f"{name!r}: {n}" for name, n in self.counts.items())
        where = f" (in {', '.join(folders)})" if folders else ""
        super().__init__(f"cameras disagree on the number of {what}: {listing}{where}")


class MissingCameraFrames(FormatError, EvidenceError):
    """A camera of the calibration has no frames in the take folder (no image folder, no video).

    Args:
        camera: the camera name.
        message: names the folder and the video files looked for.
    """

    def __init__(self, camera: str, message: str):
        self.camera = camera
        super().__init__(message)


class OptionError(TrackerError, ValueError):
    """A setting (an option class field, a command-line option) has a value out of its range.

    Also a ``ValueError``, as these checks raised before there was a typed error for them.

    Args:
        option: the option's name as the user gave it (``SolverOptions.max_iter``, ``--frames``).
        expected: what it must be ("an integer >= 1").
        got: the value given.
    """

    def __init__(self, option: str, expected: str, got: object):
        self.option = option
        self.expected = expected
        self.got = got
        super().__init__(f"{option} must be {expected}, got {got!r}")
