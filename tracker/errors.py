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
