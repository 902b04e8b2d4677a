"""The result folder of a tracking run, written frame by frame.

```
result/
  q.csv           header "frame,time,<q component names>", one row per tracked frame
  keypoints.trc   3-D keypoints (the body's keypoint names), metres, world Z-up
  frames.csv      per-frame diagnostics (iterations, RMS chamfer px, time, flags, ...)
  summary.json    totals, written at the end of the run, every 50 frames, and when it stops
                  early (Ctrl-C, an error): its frames are then q.csv's rows
```
Every row is flushed as soon as its frame is solved, so a crash at frame 500 loses nothing
before it; ``read_results`` reads a folder back, and ``read_resumable`` gives the complete
frames an interrupted run resumes from. q.csv is written and read by ``tracker.io.qcsv``.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import signal
import threading
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from tracker.errors import FormatError
from tracker.io.qcsv import q_header, q_names, q_row, read_q_csv
from tracker.io.result_folder import check_resumable, complete_lines
from tracker.io.trc import TrcWriter, read_trc
from tracker.util.atomic import write_text_atomic

#: Flags that mark a frame as failed; the others are notes: "recovered", "dropped:<camera>" (its
#: frame unreadable), "empty:<camera>" (a view predicted to show the person had no silhouette).
FAILURE_FLAGS = (
    "no_evidence", "few_points", "jump", "outside_volume", "limits", "unexplained", "mismatch", "solver_error",
    "lost_view",
)  # fmt: skip
#: Failure flags after which the fit is not trusted for the prediction (no velocity from it; the
#: last good pose stays the recovery's start). "unexplained" and "mismatch" alone are reported
#: but trusted: the fit converged, part of the image is just not matched (a limb lost, or a
#: garbage view).
DIVERGENCE_FLAGS = ("jump", "outside_volume", "limits")


class FrameRecord(NamedTuple):
    """What the frame loop keeps of a tracked frame: enough to restore its state (``restore``)
    and to total a run (``summarise``). ``FrameOutcome.record`` makes one;
    ``tracker.io.results.frame_record`` reads one back from a frames.csv row.

    Attributes:
        flags: the frame's flags (FAILURE_FLAGS and notes).
        rms_px: RMS chamfer distance of the fit, pixels; None without a fit.
        cost_per_point: the fit's cost per contour point; None without a fit.
        iterations: the fit's iterations (0 without a fit).
        fit_ms: milliseconds spent fitting; None when unknown.
        evidence_ms: milliseconds spent building the evidence; None when unknown.
        unexplained: the outline share far from the model (``tracker.track.checks``); None
            when not measured.
        disagreement: the silhouette disagreement (fraction of the observed area); None when
            not measured.
    """

    flags: tuple[str, ...] = ()
    rms_px: float | None = None
    cost_per_point: float | None = None
    iterations: int = 0
    fit_ms: float | None = None
    evidence_ms: float | None = None
    unexplained: float | None = None
    disagreement: float | None = None


FRAME_FIELDS = (
    "frame", "time", "iterations", "evaluations", "rms_px", "cost_per_point", "n_points", "n_views",
    "fit_ms", "evidence_ms", "failed", "flags", "retried", "disagreement", "unexplained",
    "unexplained_limit", "disagreement_limit",
)  # fmt: skip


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
        self._fw = csv.writer(self._frames)
        self._q.write(q_header(q_names(joint_names), time=True))
        self._fw.writerow(FRAME_FIELDS)
        self._trc = TrcWriter(self.dir / "keypoints.trc", list(keypoint_names), rate)
        #: the FrameRecord of every frame written (as frames.csv reads back)
        self.records: list[FrameRecord] = []

    def write(self, frame: int, q: np.ndarray, keypoints: np.ndarray, diagnostics: dict) -> None:
        """Append one frame (q (nq,), keypoints (K, 3) metres, diagnostics per FRAME_FIELDS).

        A Ctrl-C meanwhile waits until the frame is in every file and in ``records``, so that
        the summary written on an interrupt counts the rows of the files."""
        time = frame / self.rate
        row = {"frame": frame, "time": time, **diagnostics}
        cells = [_fmt(row.get(k, "")) for k in FRAME_FIELDS]
        with _interrupt_deferred():
            self._q.write(q_row(frame, q, time))
            self._fw.writerow(cells)
            self._trc.append(keypoints, time=time, frame_number=frame + 1)
            for f in (self._q, self._frames):
                f.flush()
                os.fsync(f.fileno())
            self.records.append(frame_record(row))

    def write_summary(self, summary: dict) -> None:
        """Write summary.json atomically."""
        write_text_atomic(
            self.dir / "summary.json", json.dumps(summary, indent=2, default=_json_default) + "\n"
        )

    def close(self) -> None:
        """Close every file."""
        self._trc.close()
        self._q.close()
        self._frames.close()

    def __enter__(self) -> ResultWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@contextmanager
def _interrupt_deferred() -> Iterator[None]:
    """SIGINT (Ctrl-C) held back while the block runs, then raised as usual (Python runs its
    signal handlers in the main thread only: elsewhere, nothing to hold back)."""
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGINT) is None:
        yield  # None: a handler set outside Python, which could not be put back
        return
    caught: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught and callable(previous):
            previous(signal.SIGINT, None)  # Python's default handler raises KeyboardInterrupt
        elif caught and previous == signal.SIG_DFL:
            signal.raise_signal(signal.SIGINT)


def _fmt(v) -> str:
    if isinstance(v, bool | np.bool_):
        return str(int(v))
    if isinstance(v, float | np.floating):
        return repr(float(v)) if math.isfinite(v) else ""
    return str(v)


def frame_record(row: Mapping[str, object]) -> FrameRecord:
    """A frames.csv row (strings, as ``csv.DictReader`` gives them, or the values written) as the
    frame loop's record of that frame; blank cells are None."""
    return FrameRecord(
        tuple(filter(None, str(row.get("flags") or "").split("|"))),
        _number(row.get("rms_px")),
        _number(row.get("cost_per_point")),
        int(float(row.get("iterations") or 0)),
        _number(row.get("fit_ms")),
        _number(row.get("evidence_ms")),
        _number(row.get("unexplained")),
        _number(row.get("disagreement")),
    )


def _number(value) -> float | None:
    if value is None or value == "":
        return None
    v = float(value)
    return v if math.isfinite(v) else None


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


# --- resuming an interrupted run ------------------------------------------------------------


def row_values(row: dict) -> dict:
    """A frames.csv row read back, as written again (the text of every field kept)."""
    return {k: v for k, v in row.items() if k not in ("frame", "time")}


def read_resumable(out_dir: Path):
    """The complete frames of an interrupted run in ``out_dir``, for ``track_take(resume=True)``:
    (frames (F,), q (F, nq), frames.csv rows).

    Only rows written to the end (a newline) in both q.csv and frames.csv count; keypoints
    are recomputed from q. The files are moved to ``out_dir/.resume/`` before they are
    written again, so an interruption while resuming loses nothing either. None when there is
    no run to resume.

    Raises:
        FormatError: the folder is not an interrupted run's (``check_resumable``: a line with
            the wrong field count, frames not consecutive from 0, files that disagree), naming
            the file and the line.
    """
    backup = out_dir / ".resume"
    names = ("q.csv", "frames.csv", "keypoints.trc", "summary.json")

    def load(folder: Path):
        q_lines = complete_lines(folder / "q.csv")
        f_lines = complete_lines(folder / "frames.csv")
        if len(q_lines) < 1:
            return None
        check_resumable(folder, FRAME_FIELDS)  # every complete row is then a frame 0, 1, 2, ...
        header = next(csv.reader(q_lines[:1]))
        if header[:2] != ["frame", "time"]:
            raise FormatError(f"{folder / 'q.csv'}: line 1: expected a header 'frame,time,...'")
        rows_q = list(csv.reader(q_lines[1:]))
        frames = [int(row[0]) for row in rows_q]
        qs = [[float(v) for v in row[2:]] for row in rows_q]
        rows = list(csv.DictReader(f_lines))
        n = min(len(qs), len(rows))
        return np.array(frames[:n], int), np.array(qs[:n], float).reshape(n, len(header) - 2), rows[:n]

    current = load(out_dir) if (out_dir / "q.csv").is_file() else None
    saved = load(backup) if backup.is_dir() else None
    if current is None and saved is None:
        return None
    if saved is not None and (current is None or len(saved[0]) >= len(current[0])):
        return saved  # a previous resume stopped while writing the frames again
    if backup.is_dir():
        shutil.rmtree(backup)
    backup.mkdir()
    for name in names:
        if (out_dir / name).is_file():
            os.replace(out_dir / name, backup / name)
    return current
