"""What runs on a worker of ``tracker batch`` (``tracker.pipeline.batch``, ``tracker.pipeline.chunks``): a take's
task (``run_take_task``), the state of a result folder (finished, resumable, new), errors as
one line, the frame progress reported to the batch as Dask events, and the submit-time checks
(paths the worker reaches, where it imports tracker from)."""

from __future__ import annotations

import json
import os
import time
import warnings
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


def run_take_task(job, options, frames: int | None = None, one_thread: bool = True) -> dict:
    """Track one take (a ``tracker.pipeline.sessions.TakeJob``) into ``job.out_dir``, or skip or resume
    it (``tracker.pipeline.batch``): batch.csv's row (``BATCH_FIELDS``) with ``status`` done, skipped or
    ``error`` (the driver retries an error once, then marks it failed). Never raises for a
    take's own fault. ``one_thread``: OpenCV and the BLAS on one thread meanwhile
    (``tracker.util.threads``)."""
    from contextlib import nullcontext

    from tracker.io.take import open_take
    from tracker.pipeline.track_take import track_take
    from tracker.util.threads import single_threaded

    t0 = time.perf_counter()
    row = {"take": job.name, "start": job.start, "status": "error", "run": ""}
    try:
        with open_take(job.take_dir, camera_map=getattr(options, "camera_map", None)) as opened:
            n_take = opened.take.n_frames
        n_total = n_take if frames is None else min(int(frames), n_take)
        state = result_state(job.out_dir, n_total)
        if state == "finished":
            summary = json.loads((job.out_dir / "summary.json").read_text())
            row.update(status="skipped", run="skipped")
        else:
            with warnings.catch_warnings(), single_threaded() if one_thread else nullcontext():
                warnings.simplefilter("ignore")  # the worker's log is nobody's console
                summary = track_take(
                    job.take_dir,
                    job.out_dir,
                    init_trc=job.init_trc,
                    options=options,
                    frames=frames,
                    resume=state == "partial",
                    progress=FrameReporter(job.name),
                )
            resumed = summary.get("resumed_from", 0)
            row.update(status="done", run=f"resumed from frame {resumed}" if resumed else "tracked")
        row.update(
            frames=summary["frames"],
            flagged_frames=summary["flagged_frames"],
            rms_px=f"{summary['rms_px_mean']:.3f}",
            fps=f"{summary['fps']:.2f}",
        )
    except Exception as exc:  # the take's fault (or the worker's): a row, not a lost batch
        row["error"] = one_line(exc)
    row["time_s"] = f"{time.perf_counter() - t0:.1f}"
    return row


def check_paths(paths: list[str], writable: list[str]) -> list[str]:
    """On a worker: the paths it cannot read (``paths``) or write into (``writable``)."""
    bad = [p for p in paths if not os.path.isdir(p)]
    bad += [p for p in writable if not (os.path.isdir(p) and os.access(p, os.W_OK))]
    return bad


def tracker_location() -> str:
    """The folder this process imports ``tracker`` from (a worker's is compared with the driver's)."""
    import tracker

    return str(Path(tracker.__file__).resolve().parent)
