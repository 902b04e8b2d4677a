"""OpenSim ``.mot`` joint-angle files (Storage format, tab-separated).

Layout written::

    tracker
    version=1
    nRows=F
    nColumns=1+N
    inDegrees=yes
    Units are S.I. units (second, meters, Newtons, ...); angles in degrees.
    endheader
    time  pelvis_tilt  pelvis_list  pelvis_rotation  pelvis_tx  pelvis_ty  pelvis_tz  abdomen_flexion ...
    0.000000  ...

The columns are the coordinates of the OpenSim model ``tracker export --format osim`` writes
(``tracker.io.osim``), so the file loads onto it as it is: the free-flyer of q becomes
``ground_pelvis``'s six coordinates, the pelvis turning about Z, X, Y (tilt, list, rotation,
degrees) of its OpenSim body axes and translating in the Y-up ground (metres,
``tracker.io.axes``); every other column is a joint angle in degrees under its joint name.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tracker.errors import FormatError
from tracker.io.osim import ROOT_COORDINATES, root_coordinates
from tracker.io.qcsv import ROOT_Q_NAMES

#: The .mot columns that replace them: ground_pelvis's coordinates on the OpenSim model.
ROOT_MOT_NAMES = ROOT_COORDINATES


@dataclass(frozen=True)
class Mot:
    """A .mot file read back.

    Attributes:
        name: the first header line.
        columns: column names after ``time``.
        times: (F,) seconds.
        values: (F, N), as in the file (degrees where ``in_degrees``).
        in_degrees: the header's ``inDegrees``.
        header: every header key=value pair.
    """

    name: str
    columns: tuple[str, ...]
    times: np.ndarray
    values: np.ndarray
    in_degrees: bool
    header: dict[str, str]


def mot_columns(q_names, qs: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
    """Columns and values of a .mot table from q.

    Args:
        q_names: the names of q's columns: the free-flyer's seven (ROOT_Q_NAMES) then joint
            angles, or joint angles only.
        qs: (F, len(q_names)), metres and radians (quaternion x, y, z, w for the root).

    Returns:
        names (N,) and values (F, N): root translation in metres (Y-up ground), angles in
        degrees.
    """
    names = tuple(q_names)
    qs = np.atleast_2d(np.asarray(qs, float))
    if qs.ndim != 2 or qs.shape[1] != len(names):
        raise ValueError(f"qs: expected shape (F, {len(names)}) for {len(names)} names, got {qs.shape}")
    if names[:7] == ROOT_Q_NAMES:
        root = root_coordinates(qs)
        values = np.hstack([np.degrees(root[:, :3]), root[:, 3:], np.degrees(qs[:, 7:])])
        return ROOT_MOT_NAMES + names[7:], values
    return names, np.degrees(qs)


def write_mot(
    path: str | os.PathLike,
    q_names,
    qs: np.ndarray,
    rate: float,
    *,
    times: np.ndarray | None = None,
    name: str = "tracker",
) -> None:
    """Write joint parameters as an OpenSim .mot file (angles in degrees).

    Args:
        path: the file to write.
        q_names: q's column names (see :func:`mot_columns`).
        qs: (F, len(q_names)) configurations.
        rate: frame rate, Hz; row i gets time i / rate unless ``times`` is given.
        times: (F,) seconds, optional.
        name: the file's name line.
    """
    names, values = mot_columns(q_names, qs)
    if not np.all(np.isfinite(values)):
        raise FormatError(f"{path}: cannot export non-finite q")
    if times is None:
        if not np.isfinite(rate) or rate <= 0:
            raise ValueError(f"rate must be a positive number of frames per second, got {rate}")
        times = np.arange(len(values)) / float(rate)
    times = np.asarray(times, float)
    if times.shape != (len(values),):
        raise ValueError(f"times: expected shape ({len(values)},), got {times.shape}")
    lines = [
        name,
        "version=1",
        f"nRows={len(values)}",
        f"nColumns={1 + len(names)}",
        "inDegrees=yes",
        "Units are S.I. units (second, meters, Newtons, ...); angles in degrees.",
        "endheader",
        "\t".join(("time", *names)),
    ]
    lines += [
        "\t".join([f"{t:.6f}", *(f"{v:.8f}" for v in row)]) for t, row in zip(times, values, strict=True)
    ]
    Path(path).write_text("\n".join(lines) + "\n")


def read_mot(path: str | os.PathLike) -> Mot:
    """Read an OpenSim .mot / .sto file (header, then a tab-separated table).

    Raises:
        FormatError: naming the file and line: no ``endheader``, bad counts, non-numbers.
    """
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise FormatError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    except StopIteration:
        raise FormatError(f"{path}: no 'endheader' line; not an OpenSim .mot file") from None
    header = {}
    for line in lines[1:end]:
        if "=" in line:
            key, value = line.split("=", 1)
            header[key.strip()] = value.strip()
    if end + 1 >= len(lines):
        raise FormatError(f"{path}: no column header after 'endheader'")
    columns = lines[end + 1].split("\t")
    if columns[0].strip().lower() != "time":
        raise FormatError(f"{path}: line {end + 2}: first column must be 'time', got {columns[0]!r}")
    rows = []
    for i, line in enumerate(lines[end + 2 :], start=end + 3):
        if not line.strip():
            continue
        cells = line.split()
        if len(cells) != len(columns):
            raise FormatError(f"{path}: line {i} has {len(cells)} values, the header has {len(columns)}")
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            raise FormatError(f"{path}: line {i}: non-numeric value") from None
    table = np.array(rows, float).reshape(len(rows), len(columns))
    for key, n in (("nRows", len(rows)), ("nColumns", len(columns))):
        if key in header and header[key].isdigit() and int(header[key]) != n:
            raise FormatError(f"{path}: header says {key}={header[key]}, the table has {n}")
    return Mot(
        name=lines[0].strip() if lines else "",
        columns=tuple(c.strip() for c in columns[1:]),
        times=table[:, 0],
        values=table[:, 1:],
        in_degrees=header.get("inDegrees", "no").lower() == "yes",
        header=header,
    )
