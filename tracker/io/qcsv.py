"""The q CSV: Pinocchio configurations, one row per frame (result q.csv, truth_q.csv, --init-q).

```
frame,time,root_x,root_y,root_z,root_qx,root_qy,root_qz,root_qw,<joint names...>
0,0.000000,0.01,...
```
The "frame" column (0-based frame index) and the "time" column (seconds) are optional when
reading; the q components follow, metres and radians, the root quaternion as x, y, z, w. Floats
are written with ``repr`` (the shortest text that reads back to the same double), lines end
with CRLF (the ``csv`` module's default, kept so that files stay byte-identical).
"""

from __future__ import annotations

import csv
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from tracker.errors import FormatError
from tracker.util.atomic import write_text_atomic

#: Names of the free-flyer's seven q components, before the body's joint names.
ROOT_Q_NAMES = ("root_x", "root_y", "root_z", "root_qx", "root_qy", "root_qz", "root_qw")
#: Line ending of every q CSV written here.
LINE_END = "\r\n"


def q_names(joint_names: Iterable[str]) -> tuple[str, ...]:
    """Column names of q: :data:`ROOT_Q_NAMES` then the body's revolute joint names."""
    return ROOT_Q_NAMES + tuple(joint_names)


def q_header(names: Sequence[str], time: bool = False) -> str:
    """The header line (with its line end): "frame[,time],<names>"."""
    return ",".join(["frame", *(["time"] if time else []), *names]) + LINE_END


def q_row(frame: int, q: np.ndarray, time: float | None = None) -> str:
    """One row (with its line end): the frame index, the time (seconds, 6 decimals) when
    given, then q (nq,) written with ``repr``."""
    cells = [str(int(frame))] + ([f"{time:.6f}"] if time is not None else [])
    return ",".join(cells + [repr(float(v)) for v in q]) + LINE_END


def write_q_csv(path: str | os.PathLike, qs: np.ndarray, names: Sequence[str]) -> None:
    """Write configurations as a q CSV (header "frame,<names>"), atomically.

    Args:
        path: the ``.csv`` file.
        qs: (F, nq) configurations (or one (nq,) configuration).
        names: the nq column names (:func:`q_names`).

    Raises:
        FormatError: ``qs`` and ``names`` disagree on nq (names the file).
    """
    qs = np.atleast_2d(np.asarray(qs, float))
    names = tuple(names)
    if qs.ndim != 2 or qs.shape[1] != len(names):
        raise FormatError(f"{path}: {qs.shape[-1]} q values per row but {len(names)} column names")
    write_text_atomic(path, q_header(names) + "".join(q_row(i, q) for i, q in enumerate(qs)))


def read_q_csv(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """Read a q CSV: frames (F,), q (F, nq), the q column names.

    The "frame" and "time" columns are optional (frames then count from 0). A last row cut
    short by a crash is ignored.

    Raises:
        FormatError: naming the file and line, on a missing, empty or duplicate header name,
            a short or long row (not the last), a cell that is not a number, a non-finite value.
    """
    path = Path(path)
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise FormatError(f"{path}: cannot read ({exc.strerror})") from None
    if not rows:
        raise FormatError(f"{path}: empty file, expected a header line")
    header = rows[0]
    if any(not n.strip() for n in header) or len(set(header)) != len(header):
        raise FormatError(f"{path}: line 1: empty or duplicate column names in the header")
    has_frame = header[0] == "frame"
    has_time = has_frame and len(header) > 1 and header[1] == "time"
    first = 2 if has_time else int(has_frame)
    frames, qs = [], []
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            if i == len(rows):  # an interrupted last line
                break
            raise FormatError(f"{path}: line {i} has {len(row)} fields, header has {len(header)}")
        try:
            frames.append(int(row[0]) if has_frame else i - 2)
            qs.append([float(v) for v in row[first:]])
        except ValueError:
            raise FormatError(f"{path}: line {i}: non-numeric value") from None
    q = np.array(qs, float).reshape(len(qs), len(header) - first)
    if not np.all(np.isfinite(q)):
        bad = int(np.argwhere(~np.isfinite(q))[0, 0]) + 2
        raise FormatError(f"{path}: line {bad}: NaN or infinite value in q")
    return np.array(frames, int), q, tuple(header[first:])
