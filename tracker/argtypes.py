"""argparse types shared by the ``tracker`` command line and the ``viz`` commands it hosts.

They live here, not in ``tracker.cli_parser``, so that ``viz.cli`` (which ``tracker.cli_parser``
loads to add its commands) does not import the ``tracker`` command line back.
"""

from __future__ import annotations

import argparse


def parse_size(text: str) -> tuple[int, int]:
    """argparse type of an image size written WIDTHxHEIGHT, e.g. 640x480."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 640x480, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"size must be positive, got {text!r}")
    return w, h
