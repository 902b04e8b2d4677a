"""argparse types shared by the ``tracker`` command line and the ``viz`` commands it hosts.

They live here, not in ``tracker.cli.parser``, so that ``viz.cli`` (which ``tracker.cli.parser``
loads to add its commands) does not import the ``tracker`` command line back.
"""

from __future__ import annotations

import argparse

from tracker.errors import EvidenceError


def parse_size(text: str) -> tuple[int, int]:
    """argparse type of an image size written WIDTHxHEIGHT, e.g. 640x480."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 640x480, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"size must be positive, got {text!r}")
    return w, h


def check_size(image_size, what: str = "image_size") -> tuple[int, int]:
    """(width, height) as positive ints; EvidenceError naming ``what`` otherwise."""
    try:
        width, height = (int(v) for v in image_size)
    except (TypeError, ValueError):
        raise EvidenceError(f"{what} must be (width, height) pixels, got {image_size!r}") from None
    if width <= 0 or height <= 0:
        raise EvidenceError(f"{what} must be positive (width, height), got {image_size!r}")
    return width, height
