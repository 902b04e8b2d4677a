"""A take's frame rate: which source states it, in the order of docs/formats.md ("The frame
rate"); ``tracker.io.take.Take.frame_rate`` asks :func:`decide_rate`."""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import NamedTuple

import numpy as np

from tracker.errors import FormatError, TrackingError

#: Frame rate, Hz, assumed (with a warning) for a take that states none: image folders without
#: take.json nor ``rate``, videos whose containers state none.
ASSUMED_RATE = 30.0
#: Videos whose frame rates differ by more than this fraction are an error (59.94 / 60 is 0.1 %).
RATE_TOLERANCE = 0.005
#: Where a take's frame rate came from (``FrameRate.source``), in the order they are tried.
RATE_SOURCES = ("take.json", "--rate", "video", "truth.trc", "assumed")
_HOW = 'give the take\'s rate with --rate HZ (or "rate" in take.json)'


class FrameRate(NamedTuple):
    """A take's frame rate and where it came from.

    Attributes:
        hz: frames per second.
        source: one of :data:`RATE_SOURCES`: take.json's "rate", the rate given to
            ``open_take`` (``tracker track --rate``), the videos' own rate, truth.trc's
            DataRate, or :data:`ASSUMED_RATE` (said in a warning).
    """

    hz: float
    source: str


def decide_rate(
    take_dir: Path,
    stated: float | None,
    override: float | None,
    video_rates: Mapping[str, float | None],
    video_files: Mapping[str, Path],
    truth_rate: Callable[[], float | None],
    stacklevel: int = 2,
) -> FrameRate:
    """The frame rate of a take.

    In order: take.json's ``stated`` rate; else the ``override`` (``--rate``); else the videos'
    own rate (that of the first camera in calibration order; videos that state none are named
    in a warning); else ``truth_rate()`` (truth.trc's DataRate, read only when needed); else
    :data:`ASSUMED_RATE`, with one warning that says how to give the rate.

    Args:
        take_dir: the take folder (named in messages).
        stated: take.json's "rate", Hz, or None.
        override: the rate given to ``open_take``, Hz, or None.
        video_rates: per camera recorded as a video, the rate its container states (Hz) or None.
        video_files: per such camera, its video file (named in messages).
        truth_rate: gives truth.trc's rate, Hz, or None without truth.trc.
        stacklevel: of the warnings, as seen from the caller of this function.

    Raises:
        FormatError: videos whose rates differ by more than :data:`RATE_TOLERANCE` (names each
            camera and its rate).
    """
    if stated is not None:
        return FrameRate(float(stated), "take.json")
    if override is not None:
        return FrameRate(float(override), "--rate")
    given = {n: r for n, r in video_rates.items() if r is not None}
    silent = [f"{n} ({video_files[n].name})" for n, r in video_rates.items() if r is None]
    if given and max(given.values()) > min(given.values()) * (1 + RATE_TOLERANCE):
        listing = ", ".join(f"{n} {r:g} Hz" for n, r in given.items())
        raise FormatError(f"{take_dir}: the videos disagree on the frame rate ({listing}); {_HOW}")
    if given:
        camera, hz = next(iter(given.items()))
        if silent:
            warnings.warn(
                f"{take_dir}: video(s) of {', '.join(silent)} state no frame rate: using {hz:g} Hz, "
                f"the rate of {camera}'s video",
                stacklevel=stacklevel + 1,
            )
        return FrameRate(hz, "video")
    truth = truth_rate()
    if truth is not None:
        return FrameRate(float(truth), "truth.trc")
    what = (
        f"video(s) of {', '.join(silent)} state no frame rate"
        if silent
        else "no take.json states the frame rate of its image folders"
    )
    warnings.warn(
        f"{take_dir}: {what}: assuming {ASSUMED_RATE:g} Hz for the times of the results; {_HOW}",
        stacklevel=stacklevel + 1,
    )
    return FrameRate(ASSUMED_RATE, "assumed")


def check_rate_option(rate, stated: float | None, meta_path: Path) -> float | None:
    """A given frame rate (``open_take(rate=)``) as a float, None staying None.

    Raises:
        TrackingError: not a positive number.
        FormatError: take.json (``meta_path``) states another rate (``stated``).
    """
    if rate is None:
        return None
    if (
        isinstance(rate, bool)
        or not isinstance(rate, (int, float, np.floating, np.integer))
        or not (math.isfinite(rate) and rate > 0)
    ):
        raise TrackingError(f"rate must be a positive number of Hz, got {rate!r}")
    if stated is not None and not math.isclose(float(stated), float(rate), rel_tol=1e-9):
        raise FormatError(
            f"{meta_path}: rate = {stated:g} Hz, but --rate {float(rate):g} was given; "
            "drop --rate or correct take.json"
        )
    return float(rate)
