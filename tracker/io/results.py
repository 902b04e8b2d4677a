"""The result folder of a tracking run, written frame by frame.

```
result/
  q.csv           header "frame,time,<q component names>", one row per tracked frame
  keypoints.trc   3-D keypoints (the body's keypoint names), metres, world Z-up
  frames.csv      per-frame diagnostics (iterations, RMS chamfer px, time, flags, ...)
  summary.json    totals, written at the end of the run (and after every frame: never stale)
```
Every row is flushed as soon as its frame is solved, so a crash at frame 500 loses nothing
before it; ``read_results`` reads a folder back, and ``last_complete_frame`` tells where an
interrupted run can resume.
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tracker.errors import FormatError
from tracker.io.trc import TrcWriter, read_trc

FRAME_FIELDS = (
    "frame", "time", "iterations", "evaluations", "rms_px", "cost_per_point", "n_points", "n_views",
    "fit_ms", "evidence_ms", "failed", "flags", "retried", "disagreement",
)  # fmt: skip


def q_names(joint_names) -> list[str]:
    """Column names of q: the free-flyer (x, y, z, qx, qy, qz, qw) then the joint angles."""
    return ["root_x", "root_y", "root_z", "root_qx", "root_qy", "root_qz", "root_qw", *joint_names]


class ResultWriter:
    """Streams a tracking run's outputs into a result folder.

    Args:
        out_dir: the folder (created).
        joint_names: the body's revolute joint names (q.csv header).
        keypoint_names: the body's keypoint names (keypoints.trc).
        rate: frame rate, Hz.

    The files are truncated; to resume a run, read it back (``read_results``) and write its
    frames again before the new ones.
    """

    def __init__(self, out_dir, joint_names, keypoint_names, rate: float):
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.rate = float(rate)
        self._q = open(self.dir / "q.csv", "w", newline="")
        self._frames = open(self.dir / "frames.csv", "w", newline="")
        self._qw = csv.writer(self._q)
        self._fw = csv.writer(self._frames)
        self._qw.writerow(["frame", "time", *q_names(joint_names)])
        self._fw.writerow(FRAME_FIELDS)
        self._trc = TrcWriter(self.dir / "keypoints.trc", list(keypoint_names), rate)
        self.records: list[dict] = []

    def write(self, frame: int, q: np.ndarray, keypoints: np.ndarray, diagnostics: dict) -> None:
        """Append one frame (q (nq,), keypoints (K, 3) metres, diagnostics per FRAME_FIELDS)."""
        time = frame / self.rate
        self._qw.writerow([frame, f"{time:.6f}", *(repr(float(v)) for v in q)])
        row = {"frame": frame, "time": time, **diagnostics}
        self._fw.writerow([_fmt(row.get(k, "")) for k in FRAME_FIELDS])
        self._trc.append(keypoints, time=time, frame_number=frame + 1)
        for f in (self._q, self._frames):
            f.flush()
            os.fsync(f.fileno())
        self.records.append(row)

    def write_summary(self, summary: dict) -> None:
        """Write summary.json atomically."""
        tmp = self.dir / ".summary.json.tmp"
        tmp.write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
        os.replace(tmp, self.dir / "summary.json")

    def close(self) -> None:
        """Close every file."""
        self._trc.close()
        self._q.close()
        self._frames.close()

    def __enter__(self) -> ResultWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _fmt(v) -> str:
    if isinstance(v, bool | np.bool_):
        return str(int(v))
    if isinstance(v, float | np.floating):
        return repr(float(v)) if math.isfinite(v) else ""
    return str(v)


def _json_default(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")


@dataclass(frozen=True)
class Results:
    """A result folder read back.

    Attributes:
        frames: (F,) frame indices.
        q: (F, nq) joint parameters.
        q_names: column names of q.
        keypoint_names: keypoint names.
        keypoints: (F, K, 3) metres.
        diagnostics: per-frame rows of frames.csv (dicts of strings).
        summary: summary.json content ({} if absent).
    """

    frames: np.ndarray
    q: np.ndarray
    q_names: tuple[str, ...]
    keypoint_names: tuple[str, ...]
    keypoints: np.ndarray
    diagnostics: list[dict]
    summary: dict


def write_q_csv(path, qs: np.ndarray, names) -> None:
    """Write configurations (F, nq) as a q.csv (header "frame,<names>"), e.g. for --init-q."""
    qs = np.atleast_2d(np.asarray(qs, float))
    names = list(names)
    if qs.shape[1] != len(names):
        raise FormatError(f"{path}: {qs.shape[1]} q values per row but {len(names)} column names")
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["frame", *names])
        for i, q in enumerate(qs):
            w.writerow([i, *(repr(float(v)) for v in q)])


def read_q_csv(path) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """Read a q.csv (ours, or a truth_q.csv): frames (F,), q (F, nq), column names.

    The "frame" and "time" columns are optional (frames then count from 0).

    A last row cut short by a crash is ignored. Raises FormatError naming the file and line.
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


def read_results(out_dir) -> Results:
    """Read a result folder (complete or interrupted)."""
    d = Path(out_dir)
    frames, q, names = read_q_csv(d / "q.csv")
    trc = read_trc(d / "keypoints.trc")
    n = min(len(frames), trc.points.shape[0])
    diag = []
    if (d / "frames.csv").is_file():
        with open(d / "frames.csv", newline="") as f:
            diag = [row for row in csv.DictReader(f) if row.get("flags") is not None][:n]
    summary = json.loads((d / "summary.json").read_text()) if (d / "summary.json").is_file() else {}
    return Results(frames[:n], q[:n], names, tuple(trc.names), trc.points[:n], diag, summary)
