"""TRC files: OpenSim's tab-separated format for named 3-D marker trajectories.

Layout::

    PathFileType  4  (X/Y/Z)  walk.trc
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames
    30.0  30.0  39  17  m  30.0  1  39
    Frame#  Time  Hip  (tab)(tab)  RHip ...
            X1  Y1  Z1  X2 ...
    (blank line)
    1  0.000000  x y z  x y z ...

In memory, points are always metres in the library's Z-up world (x forward, y left, z up).
Files in mm or cm are scaled; Y-up files are read and written with ``up="y"`` in Pose2Sim's
convention, the one every Y-up file of the library uses (``tracker.io.axes``): file
``(X, Y, Z) = (y, z, x)`` of our world, so ``(x, y, z) = (Z, X, Y)``.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

import numpy as np

from tracker.errors import FormatError
from tracker.io.axes import from_y_up, to_y_up
from tracker.io.vertical import Vertical, check_up_setting, decide_up
from tracker.util.atomic import write_text_atomic

#: Metres per file unit.
UNITS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2}
#: Width of the NumFrames / OrigNumFrames cells written by :class:`TrcWriter` (patched in place).
_COUNT_WIDTH = 10
_HEADER_KEYS = ("DataRate", "NumFrames", "NumMarkers", "Units")


@dataclass(frozen=True, eq=False)
class Trc:
    """Marker trajectories read from a TRC file.

    Attributes:
        names: the K marker names, in file order.
        points: (F, K, 3) metres, Z-up world; NaN where a marker is missing. Read-only.
        times: (F,) seconds.
        frame_numbers: (F,) int, as in the file's ``Frame#`` column.
        rate: frame rate, Hz (the header's ``DataRate``).
        units: the file's units (``"m"``, ``"mm"`` or ``"cm"``); ``points`` are metres anyway.
    """

    names: tuple[str, ...]
    points: np.ndarray
    times: np.ndarray
    frame_numbers: np.ndarray
    rate: float
    units: str = "m"

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return self.points.shape[0]

    @property
    def n_markers(self) -> int:
        """Number of markers K."""
        return len(self.names)

    def first(self, n: int) -> Trc:
        """The first ``n`` frames (all of them when ``n`` >= F), the rest as it is."""
        n = int(n)
        return Trc(self.names, self.points[:n], self.times[:n], self.frame_numbers[:n], self.rate, self.units)

    def frame(self, i: int) -> dict[str, np.ndarray]:
        """Frame ``i`` (0-based row index, negative allowed) as ``{name: (3,) metres}``."""
        return dict(zip(self.names, self.points[i], strict=True))

    def marker(self, name: str) -> np.ndarray:
        """(F, 3) metres: the trajectory of marker ``name``.

        Raises:
            FormatError: if there is no such marker; lists the available names.
        """
        if name not in self.names:
            raise FormatError(f"no marker {name!r} in TRC; markers: {', '.join(self.names)}")
        return self.points[:, self.names.index(name)]


def _check_up(up: str) -> None:
    if up not in ("z", "y"):
        raise ValueError(f"up must be 'z' or 'y', got {up!r}")


def _cell(cell: str) -> float:
    return float(cell) if cell.strip() else np.nan


def read_trc(path: str | os.PathLike, up: str = "z", flag: str = "up") -> Trc:
    """Read a TRC file.

    Tolerates blank cells and short rows (missing markers, read as NaN), CRLF line ends, and a
    ``NumFrames`` that disagrees with the data rows (warns; the rows win).

    Args:
        path: the ``.trc`` file.
        up: ``"z"`` if the file is Z-up like our world, ``"y"`` for a Y-up file (Pose2Sim's axes,
            ``tracker.io.axes``), ``"auto"`` to tell from the markers (``tracker.io.vertical``:
            a warning when they cannot tell, then Z-up).
        flag: what forces the axis, named in that warning (``"--init-up"``).

    Returns:
        The trajectories in metres, Z-up.

    Raises:
        FormatError: naming the file and the line or field, on a malformed header, a
            non-numeric cell, or marker names that disagree with ``NumMarkers``.
    """
    check_up_setting(up)
    try:
        with open(path, encoding="utf-8", errors="replace", newline=None) as f:
            lines = f.read().split("\n")
    except OSError as e:
        raise FormatError(f"{path}: cannot read TRC file ({e})") from None
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise FormatError(f"{path}: line 1: not a TRC file (expected a 'PathFileType' header)")
    keys = [c.strip() for c in lines[1].split("\t")]
    values = [c.strip() for c in lines[2].split("\t")]
    header = dict(zip(keys, values, strict=False))
    for key in _HEADER_KEYS:
        if key not in keys:
            raise FormatError(f"{path}: line 2: missing header field {key!r}")
        if not header.get(key):
            raise FormatError(f"{path}: line 3: no value for header field {key!r}")

    def number(key: str, kind: type):
        try:
            v = float(header[key])
            if not (np.isfinite(v) and v >= 0) or (kind is int and not v.is_integer()):
                raise ValueError
        except ValueError:
            raise FormatError(
                f"{path}: line 3: header field {key!r} = {header[key]!r} is not a valid "
                f"{'count' if kind is int else 'rate'}"
            ) from None
        return kind(v)

    rate, n_frames = number("DataRate", float), number("NumFrames", int)
    n_markers = number("NumMarkers", int)
    if rate <= 0:
        raise FormatError(f"{path}: line 3: header field 'DataRate' must be positive, got {rate}")
    units = header["Units"]
    if units not in UNITS:
        raise FormatError(f"{path}: line 3: Units = {units!r}; supported: {', '.join(UNITS)}")
    if not lines[3].startswith("Frame#"):
        raise FormatError(f"{path}: line 4: expected 'Frame#\\tTime\\t<marker names>'")
    names = tuple(c.strip() for c in lines[3].split("\t")[2:] if c.strip())
    if len(names) != n_markers:
        raise FormatError(f"{path}: line 4: {len(names)} marker names but NumMarkers = {n_markers} (line 3)")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise FormatError(f"{path}: line 4: duplicate marker names: {', '.join(dup)}")

    width = 2 + 3 * n_markers
    rows, frames, times = [], [], []
    for lineno, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        cells = line.split("\t")
        if len(cells) > width and any(c.strip() for c in cells[width:]):
            raise FormatError(
                f"{path}: line {lineno}: {len(cells) - 2} coordinate cells, more than the "
                f"{3 * n_markers} of {n_markers} markers"
            )
        cells = cells[:width] + [""] * (width - len(cells))
        try:
            frame = float(cells[0])
            if not frame.is_integer():
                raise ValueError
            frames.append(int(frame))
        except ValueError:
            raise FormatError(f"{path}: line {lineno}: Frame# {cells[0]!r} is not an integer") from None
        try:
            times.append(float(cells[1]))
        except ValueError:
            raise FormatError(f"{path}: line {lineno}: Time {cells[1]!r} is not a number") from None
        try:
            rows.append([_cell(c) for c in cells[2:]])
        except ValueError:
            for j, c in enumerate(cells[2:]):
                try:
                    _cell(c)
                except ValueError:
                    raise FormatError(
                        f"{path}: line {lineno}: marker {names[j // 3]!r} {'XYZ'[j % 3]}{j // 3 + 1}"
                        f" = {c!r} is not a number"
                    ) from None
    if len(rows) != n_frames:
        warnings.warn(
            f"{path}: header says NumFrames = {n_frames} but the file has {len(rows)} data rows;"
            " using the rows",
            stacklevel=2,
        )
    P = np.array(rows, dtype=np.float64).reshape(len(rows), n_markers, 3) * UNITS[units]
    if up == "auto":
        up = decide_up(path, names, P, flag=flag).up
    if up == "y":
        P = from_y_up(P)
    arrays = [P, np.array(times, dtype=np.float64), np.array(frames, dtype=np.int64)]
    for a in arrays:
        a.flags.writeable = False
    return Trc(names, arrays[0], arrays[1], arrays[2], rate, units)


def trc_vertical(path: str | os.PathLike, setting: str = "auto", flag: str = "up") -> Vertical:
    """How ``read_trc(path, up=setting)`` reads the file's vertical axis, and the line saying
    so (``tracker.io.vertical.decide_up``; its warnings when the markers cannot tell or disagree
    with a forced ``setting``). ``Vertical.up`` is then ``"z"`` or ``"y"``, never ``"auto"``."""
    raw = read_trc(path)  # the file's own axes
    return decide_up(path, raw.names, raw.points, setting, flag)


def _check_names(path, names) -> tuple[str, ...]:
    names = tuple(names)
    for n in names:
        if not isinstance(n, str) or not n.strip() or any(ch in n for ch in "\t\r\n"):
            raise FormatError(f"{path}: invalid marker name {n!r} (non-empty, no tab/newline)")
    if len(set(names)) != len(names):
        raise FormatError(f"{path}: duplicate marker names in {names}")
    if not names:
        raise FormatError(f"{path}: no marker names")
    return names


def _header(file_name: str, names, rate: float, units: str, n_frames: int) -> tuple[str, int, int]:
    """The five header lines and a blank line; plus offsets of the two frame-count cells."""
    count = f"{n_frames:<{_COUNT_WIDTH}d}"
    head = (
        f"PathFileType\t4\t(X/Y/Z)\t{file_name}\n"
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame"
        "\tOrigNumFrames\n"
    )
    r = repr(float(rate))
    pre_count = f"{head}{r}\t{r}\t"
    pre_orig = f"{pre_count}{count}\t{len(names)}\t{units}\t{r}\t1\t"
    axes = "\t".join(f"{a}{i}" for i in range(1, len(names) + 1) for a in "XYZ")
    text = f"{pre_orig}{count}\nFrame#\tTime\t" + "\t\t\t".join(names) + f"\t\t\n\t\t{axes}\n\n"
    return text, len(pre_count.encode()), len(pre_orig.encode())


def _row(frame: int, time: float, values: np.ndarray, decimals: int) -> str:
    cells = ["" if np.isnan(v) else f"{v:.{decimals}f}" for v in values.ravel()]
    return f"{frame}\t{time:.{decimals}f}\t" + "\t".join(cells) + "\n"


def _to_file(path, points: np.ndarray, n_markers: int, units: str, up: str) -> np.ndarray:
    """(..., K, 3) metres Z-up -> file units and axes, with shape and finiteness checks."""
    P = np.asarray(points, dtype=np.float64)
    if P.shape[-2:] != (n_markers, 3):
        raise FormatError(f"{path}: points of shape {P.shape}, expected (..., {n_markers}, 3)")
    if np.isinf(P).any():
        raise FormatError(f"{path}: infinite coordinate (use NaN for a missing marker)")
    if up == "y":
        P = to_y_up(P)
    return P / UNITS[units]


class TrcWriter:
    """Stream a TRC file frame by frame; a crash loses nothing already appended.

    Every :meth:`append` writes one row, patches ``NumFrames`` / ``OrigNumFrames`` in the
    header (fixed-width cells, padded with spaces) and flushes, so the file is a valid TRC after
    each row. Use as a context manager, or call :meth:`close`.

    Args:
        path: the ``.trc`` file to create (overwritten).
        names: the K marker names.
        rate: frame rate, Hz.
        units: file units, ``"m"``, ``"mm"`` or ``"cm"``; appended points are metres anyway.
        up: ``"z"`` to write our Z-up axes, ``"y"`` for a Y-up file (Pose2Sim's axes, ``tracker.io.axes``).
        decimals: digits after the decimal point (10 keeps 1e-10 m in metres).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        names,
        rate: float,
        units: str = "m",
        up: str = "z",
        decimals: int = 10,
    ):
        _check_up(up)
        if units not in UNITS:
            raise ValueError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
        if not (np.isfinite(rate) and rate > 0):
            raise FormatError(f"{path}: rate must be a positive number of Hz, got {rate!r}")
        self.path = Path(path)
        self.names = _check_names(path, names)
        self.rate, self.units, self.up, self.decimals = float(rate), units, up, decimals
        self.n_frames = 0
        text, self._count_at, self._orig_at = _header(self.path.name, self.names, rate, units, 0)
        self._file = open(self.path, "wb")  # binary: seek to byte offsets to patch the counts
        self._file.write(text.encode())
        self._file.flush()

    def append(self, points: np.ndarray, time: float | None = None, frame_number: int | None = None) -> None:
        """Write one frame.

        Args:
            points: (K, 3) metres, Z-up world; NaN rows for missing markers (blank cells).
            time: seconds; default ``n / rate`` for the n-th appended frame (0-based).
            frame_number: the ``Frame#`` cell; default n + 1.
        """
        if self._file.closed:
            raise FormatError(f"{self.path}: TrcWriter is closed")
        P = _to_file(self.path, points, len(self.names), self.units, self.up)
        if P.ndim != 2:
            raise FormatError(f"{self.path}: append takes one frame (K, 3), got {P.shape}")
        n = self.n_frames
        t = n / self.rate if time is None else float(time)
        f = self._file
        f.write(_row(n + 1 if frame_number is None else int(frame_number), t, P, self.decimals).encode())
        self.n_frames = n + 1
        self._patch_counts()

    def _patch_counts(self) -> None:
        count = f"{self.n_frames:<{_COUNT_WIDTH}d}".encode()
        end = self._file.tell()
        for offset in (self._count_at, self._orig_at):
            self._file.seek(offset)
            self._file.write(count)
        self._file.seek(end)
        self._file.flush()

    def close(self) -> None:
        """Patch the frame counts and close the file (idempotent)."""
        if not self._file.closed:
            self._patch_counts()
            self._file.close()

    def __enter__(self) -> TrcWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def write_trc(
    path: str | os.PathLike,
    names,
    points: np.ndarray,
    rate: float,
    times: np.ndarray | None = None,
    units: str = "m",
    up: str = "z",
    frame_numbers: np.ndarray | None = None,
    decimals: int = 10,
) -> None:
    """Write a whole TRC file atomically (temporary file, then rename).

    Args:
        path: the ``.trc`` file.
        names: the K marker names.
        points: (F, K, 3) metres, Z-up world; NaN for missing markers (written as blank cells).
        rate: frame rate, Hz.
        times: (F,) seconds; default ``arange(F) / rate``.
        units: file units, ``"m"``, ``"mm"`` or ``"cm"``.
        up: ``"z"`` to keep our axes, ``"y"`` to write a Y-up file (Pose2Sim's axes, ``tracker.io.axes``).
        frame_numbers: (F,) ints for the ``Frame#`` column; default 1..F.
        decimals: digits after the decimal point.
    """
    _check_up(up)
    if units not in UNITS:
        raise ValueError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
    if not (np.isfinite(rate) and rate > 0):
        raise FormatError(f"{path}: rate must be a positive number of Hz, got {rate!r}")
    names = _check_names(path, names)
    P = _to_file(path, points, len(names), units, up)
    if P.ndim != 3:
        raise FormatError(f"{path}: points of shape {P.shape}, expected (F, {len(names)}, 3)")
    F = P.shape[0]
    times = np.arange(F) / rate if times is None else np.asarray(times, dtype=np.float64)
    frames = np.arange(1, F + 1) if frame_numbers is None else np.asarray(frame_numbers)
    if times.shape != (F,) or frames.shape != (F,):
        raise FormatError(f"{path}: times / frame_numbers must have shape ({F},)")
    p = Path(path)
    text = _header(p.name, names, rate, units, F)[0]
    body = "".join(_row(int(frames[i]), float(times[i]), P[i], decimals) for i in range(F))
    write_text_atomic(p, text + body)
