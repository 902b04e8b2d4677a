"""One frame of a take's cameras as read tolerantly: per camera its image, its mask and why
either is unreadable (``tracker.io.frames.TakeFrames.read_available``)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class CameraFrame(NamedTuple):
    """One camera's frame, read tolerantly (``TakeFrames.read_camera_available``).

    Attributes:
        image: (H, W, 3) BGR / (H, W) grey uint8, or None when unreadable.
        mask: (H, W) uint8, or None when unreadable or not asked for.
        has_mask: True when a mask was asked for and the camera has masks.
        problem: why the image or mask is unreadable (names the file), or None.
    """

    image: np.ndarray | None
    mask: np.ndarray | None
    has_mask: bool
    problem: str | None


class AvailableFrame(NamedTuple):
    """One frame of every camera, read tolerantly (``TakeFrames.read_available``).

    Attributes:
        images: per camera, (H, W, 3) BGR / (H, W) grey uint8, or None when unreadable.
        masks: per camera with masks, (H, W) uint8 or None when unreadable; None when masks
            were not asked for.
        problems: per camera whose frame or mask was unreadable, the reason (names the file).
    """

    images: dict[str, np.ndarray | None]
    masks: dict[str, np.ndarray | None] | None
    problems: dict[str, str]

    @classmethod
    def of(cls, cameras: dict[str, CameraFrame], masks: bool) -> AvailableFrame:
        """The frame of every camera from each camera's ``CameraFrame`` (in camera order)."""
        images = {name: c.image for name, c in cameras.items()}
        mask_images = {name: c.mask for name, c in cameras.items() if c.has_mask} if masks else None
        problems = {name: c.problem for name, c in cameras.items() if c.problem is not None}
        return cls(images, mask_images, problems)
