"""Which axis of a marker file is up: told from the body's markers (head above the feet).

A TRC of a person says its vertical axis through its markers: over the frames, the head (Head,
Neck or Nose) lies above the feet (ankles, toes, heels) by most of a body height, along one
axis and with one sign. :func:`decide_up` finds that axis and says how the file is read:
``"z"`` (Z-up like our world, read as it is) or ``"y"`` (Y-up, converted with the one Y-up
convention of ``tracker.io.axes``). A file whose markers cannot tell (no head or no foot
marker, a person lying down, a single marker), or tell another axis than +Z or +Y, is read
Z-up with a warning saying how to force the axis.
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np

#: How a marker file's vertical axis may be set: told from the markers, or forced.
UP_SETTINGS = ("auto", "y", "z")
#: Markers high and low on a standing body (OpenPose / Pose2Sim names), each as (word, names):
#: the first group a file has markers of is used (a file without head markers still has
#: shoulders above its ankles).
TOP_MARKERS = (
    ("head", ("Head", "Neck", "Nose")),
    ("shoulders", ("RShoulder", "LShoulder")),
    ("hips", ("Hip", "RHip", "LHip")),
)
BOTTOM_MARKERS = (
    ("ankles", ("RAnkle", "LAnkle", "RBigToe", "LBigToe", "RSmallToe", "LSmallToe", "RHeel", "LHeel")),
    ("knees", ("RKnee", "LKnee")),
)
#: The head must be at least this far above the feet along the vertical (median over frames, m):
#: a crouching adult is still ~0.6 m tall, so this only rules out a body lying flat.
MIN_HEIGHT = 0.3
#: Share of the frames in which the head must lie above the feet along that axis.
MIN_CONSISTENT = 0.9
#: Over the take (the median of the frames' feet-to-head vectors), that axis must be this many
#: times longer than either other one.
DOMINANCE = 2.0
#: The detected axis each reading mode expects.
EXPECTED = {"z": "+Z", "y": "+Y"}


class Vertical(NamedTuple):
    """How a marker file's vertical axis is read (:func:`decide_up`).

    Attributes:
        up: ``"z"`` (read as it is) or ``"y"`` (converted from Y-up, ``tracker.io.axes``).
        axis: the file axis the markers put the head above the feet along (``"+Y"``, ``"-Z"``,
            ...), or None when they cannot tell.
        message: one line saying which axis was taken and why, for the user; None when a
            warning said it instead (the markers could not tell, or disagree with a forced
            setting).
    """

    up: str
    axis: str | None
    message: str | None


def check_up_setting(up: str, allowed: tuple[str, ...] = UP_SETTINGS) -> None:
    """Raise ValueError unless ``up`` is one of ``allowed``."""
    if up not in allowed:
        raise ValueError(f"up must be one of {', '.join(map(repr, allowed))}, got {up!r}")


def vertical_axis(names, points_file: np.ndarray) -> tuple[str | None, str]:
    """The file axis along which the head lies above the feet, or None, and why (the
    shoulders or hips stand in for a missing head, the knees for missing feet).

    Args:
        names: the K marker names.
        points_file: (F, K, 3) metres in the file's own axes; NaN for missing markers.

    Returns:
        (axis, reason): axis like ``"+Y"`` or None; reason a few words (``"head above ankles"``,
        or why the markers cannot tell).
    """
    names = list(names)
    high, top = _group(names, TOP_MARKERS)
    low, bottom = _group(names, BOTTOM_MARKERS)
    if not top or not bottom:
        return None, "no head, shoulder or hip markers and no ankle, toe or knee markers to compare"
    P = np.asarray(points_file, float)
    d = _nanmean(P[:, top]) - _nanmean(P[:, bottom])  # (F, 3): feet to head, per frame
    d = d[np.isfinite(d).all(axis=1)]
    if not len(d):
        return None, f"no frame has both {high} and {low} markers"
    median = np.median(d, axis=0)
    a = int(np.argmax(np.abs(median)))
    sign = 1.0 if median[a] > 0 else -1.0
    axis = f"{'+' if sign > 0 else '-'}{'XYZ'[a]}"
    # the head above the feet along that axis in most frames (a high kick or a bow leaves it
    # above the feet's mean, not always along the largest axis), and that axis well ahead of
    # the others over the take
    consistent = float(np.mean(sign * d[:, a] > 0))
    others = np.delete(np.abs(median), a)
    if abs(median[a]) < MIN_HEIGHT:
        return None, f"{high} within {abs(median[a]):.2f} m of the {low} along every axis"
    if consistent < MIN_CONSISTENT or abs(median[a]) < DOMINANCE * others.max():
        return None, f"{high} above {low} along {axis} in only {100 * consistent:.0f}% of the frames"
    return axis, f"{high} above {low}"


def _group(names: list[str], groups) -> tuple[str, list[int]]:
    """(word, marker indices) of the first group of ``groups`` with a marker in ``names``."""
    for word, group in groups:
        found = [names.index(n) for n in group if n in names]
        if found:
            return word, found
    return "", []


def _nanmean(points: np.ndarray) -> np.ndarray:
    """(F, M, 3) -> (F, 3) mean over the finite markers of each frame (NaN when none is)."""
    finite = np.isfinite(points).all(axis=2, keepdims=True)
    count = finite.sum(axis=1)
    total = np.where(finite, points, 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def decide_up(path, names, points_file: np.ndarray, setting: str = "auto", flag: str = "up") -> Vertical:
    """How to read a marker file's vertical axis, with the line (or the warning) saying so.

    Args:
        path: the file, as named in the messages.
        names: the K marker names.
        points_file: (F, K, 3) metres in the file's own axes.
        setting: ``"auto"`` (from the markers: +Z is read as is, +Y converted, anything else
            read Z-up with a warning), or ``"z"`` / ``"y"`` to force it (a warning when the
            markers clearly say otherwise).
        flag: what forces the axis, for the messages (``"--init-up"``, or ``"up"``: a keyword).
    """
    check_up_setting(setting)
    axis, reason = vertical_axis(names, points_file)
    force = f"{flag} y|z" if flag.startswith("-") else f"{flag}='y'|'z'"
    if setting != "auto":
        told = f"{flag} {setting}" if flag.startswith("-") else f"{flag}={setting!r}"
        if axis is not None and axis != EXPECTED[setting]:
            warnings.warn(
                f"{path}: read as {setting.upper()}-up as {told} says, but its markers say the "
                f"vertical axis is {axis} ({reason})",
                stacklevel=3,
            )
            return Vertical(setting, axis, None)
        converted = ", converted to Z-up" if setting == "y" else ""
        return Vertical(setting, axis, f"{path}: read as {setting.upper()}-up ({told}){converted}")
    if axis == "+Z":
        return Vertical("z", axis, f"{path}: vertical axis +Z ({reason}), read as it is (Z-up)")
    if axis == "+Y":
        return Vertical("y", axis, f"{path}: vertical axis +Y ({reason}), converted to Z-up")
    if axis is None:
        warnings.warn(
            f"{path}: cannot tell the vertical axis from the markers ({reason}): read as Z-up; "
            f"{force} forces it",
            stacklevel=3,
        )
    else:
        warnings.warn(
            f"{path}: its markers say the vertical axis is {axis} ({reason}), neither +Z nor +Y "
            f"(Pose2Sim's Y-up): read as Z-up; {force} forces it",
            stacklevel=3,
        )
    return Vertical("z", axis, None)
