"""What a task of ``tracker batch`` needs on its worker (``tracker.batch``, ``tracker.chunks``):
the state of a result folder (finished, resumable, new), errors as one line, and the frame
progress reported to the batch as Dask events."""

from __future__ import annotations

import json
import time
from pathlib import Path

from tracker.errors import TrackerError

#: A worker reports a take's frames at most this often, seconds.
PROGRESS_EVERY_S = 1.0
#: The Dask event topic of the frame progress.
PROGRESS_TOPIC = "tracker-batch-progress"


def _complete_rows(path: Path) -> int:
    """Data rows of a CSV written to their end (a newline), 0 when absent."""
    if not path.is_file():
        return 0
    data = path.read_bytes()
    return max(0, data.count(b"\n") - 1)


def result_state(out_dir: Path, n_total: int) -> str:
    """What a take's result folder holds: ``finished`` (``n_total`` frames and their summary),
    ``partial`` (an interrupted run with at least one complete frame: resumable) or ``new``."""
    rows = max(_complete_rows(out_dir / "q.csv"), _complete_rows(out_dir / ".resume" / "q.csv"))
    if rows >= 1 and not (out_dir / "body.urdf").is_file():
        return "new"
    summary = out_dir / "summary.json"
    if rows == n_total and not (out_dir / ".resume").exists() and summary.is_file():
        try:
            if json.loads(summary.read_text()).get("frames") == n_total:
                return "finished"
        except (OSError, json.JSONDecodeError):
            pass
    return "partial" if rows >= 1 else "new"


def one_line(exc: BaseException) -> str:
    """An error as one line: a TrackerError's message, else ``Type: message``."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if isinstance(exc, TrackerError) else f"{type(exc).__name__}: {text}"


class FrameReporter:
    """``track_take``'s progress callback on a worker: the take's frames as Dask events."""

    def __init__(self, name: str):
        self.name = name
        self._last = 0.0
        try:
            from distributed import get_worker

            self._worker = get_worker()
        except (ImportError, ValueError):  # not on a Dask worker (a test, a plain call)
            self._worker = None

    def __call__(self, outcome, total: int) -> None:
        now = time.monotonic()
        done = outcome.frame + 1
        if self._worker is None or (now - self._last < PROGRESS_EVERY_S and done < total):
            return
        self._last = now
        self._worker.log_event(PROGRESS_TOPIC, {"take": self.name, "done": done, "total": total})
