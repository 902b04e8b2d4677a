"""Many takes at once: ``tracker batch ROOT --out OUT`` runs ``track_take`` on every take folder
under ROOT as tasks on Dask (``dask.distributed``, extra ``batch``; docs/batch.md).

    ROOT/                              OUT/
      calibration/calib.toml   ->        batch.csv            one row per take (BATCH_FIELDS)
      P01/walk_1/videos/...              P01/walk_1/q.csv ... as ``tracker track`` writes them
      P01/walk_1/init.trc                P02/jump/q.csv ...
      P02/jump/images/...

A take folder holds images/ or videos/ and a calibration: its own, or one shared by a folder
above (``tracker.pipeline.sessions``, Pose2Sim's session layout). Its start is its ``init.trc`` (or
the file ``init`` names, ``tracker batch --init truth.trc``) when it has one, else the automatic
start (extra ``video``).

Each take is one task. A task decides from the take's result folder what to do: a finished
result is skipped, an interrupted one resumed (``track_take(resume=True)``: the same result,
bit for bit, as an unbroken run), anything else tracked from the start. A take whose task fails
(an error, or its worker dying) is submitted once more, then marked ``failed`` with its one-line
error; the batch goes on. Workers read the takes and write the results where they are: ROOT and
OUT must be paths every worker reaches (a shared filesystem), checked before any take is sent.
"""

from __future__ import annotations

import csv
import io
import json
import os
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

from tracker.errors import FormatError, TrackerError
from tracker.pipeline.sessions import INIT_TRC, TakeJob, find_takes, start_lines
from tracker.pipeline.worker import PROGRESS_TOPIC, check_paths, run_take_task, tracker_location
from tracker.pipeline.worker import one_line as _one_line

#: The batch's table, in OUT.
BATCH_CSV = "batch.csv"
#: batch.csv's columns: ``status`` is done, skipped (finished by an earlier run) or failed;
#: ``run`` says what this run did (tracked, resumed from frame N, skipped, or nothing);
#: ``attempts`` counts the tasks sent; ``rms_px`` is summary.json's ``rms_px_mean``; ``fps``
#: the tracking's own (summary.json, this session's frames), ``time_s`` the task's wall time;
#: ``seam_mm`` the worst keypoint jump at a chunked take's seams (``--chunk``).
BATCH_FIELDS = (
    "take", "status", "run", "attempts", "frames", "flagged_frames", "rms_px", "fps", "time_s", "start",
    "seam_mm", "error",
)  # fmt: skip
INSTALL_HINT = 'pip install -e ".[batch]"  (dask[distributed])'


# ---------------------------------------------------------------------------------------------
# The driver


@dataclass(frozen=True)
class BatchReport:
    """What a batch did.

    Attributes:
        rows: batch.csv's rows (dicts of ``BATCH_FIELDS``), in take order.
        csv_path: OUT/batch.csv.
        wall_s: the batch's wall time, seconds (cluster start included).
        workers: the Dask workers that ran it.
        warnings: things the user should know (workers importing another tracker).
        init: the start TRC's name the batch was given (``--init``), or None (``init.trc``).
    """

    rows: tuple[dict, ...]
    csv_path: Path
    wall_s: float
    workers: int
    warnings: tuple[str, ...] = ()
    init: str | None = None

    def count(self, status: str) -> int:
        return sum(1 for r in self.rows if r["status"] == status)


def _dask():
    try:
        import distributed
    except ImportError:
        raise TrackerError(f"batch needs Dask: {INSTALL_HINT}") from None
    return distributed


def connect(scheduler: str | None = None, n_workers: int | None = None):
    """A Dask client: of the scheduler at ``scheduler`` (an address such as
    ``tcp://10.0.0.5:8786``, or a scheduler file written by ``dask scheduler
    --scheduler-file``), else of a new ``LocalCluster`` of ``n_workers`` single-threaded
    processes (default: one per core). Returns (client, cluster or None)."""
    distributed = _dask()
    if scheduler:
        if Path(scheduler).is_file():
            return distributed.Client(scheduler_file=scheduler), None
        return distributed.Client(scheduler), None
    if n_workers is None:
        n_workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    # Dask's nannies run numpy's BLAS on one thread (OMP/MKL/OPENBLAS_NUM_THREADS=1): the
    # results are then reproducible to the bit, which multithreaded BLAS is not (docs/batch.md)
    cluster = distributed.LocalCluster(
        n_workers=max(1, int(n_workers)), threads_per_worker=1, processes=True, dashboard_address=None
    )
    return distributed.Client(cluster), cluster


def _check_cluster(client, jobs: list[TakeJob], out: Path, wait_s: float) -> list[str]:
    """Before any take is sent: every worker reaches every take and can write OUT (else a
    TrackerError naming the worker and the path); warnings for workers importing another
    tracker than this process."""
    try:
        client.wait_for_workers(1, timeout=wait_s)
    except (TimeoutError, OSError):
        raise TrackerError(
            f"batch: no Dask worker joined {client.scheduler.address} in {wait_s:g} s"
        ) from None
    takes = [str(j.take_dir) for j in jobs]
    unreachable = client.run(check_paths, takes, [str(out)])
    for worker, bad in sorted(unreachable.items()):
        if bad:
            more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
            raise TrackerError(
                f"batch: worker {worker} cannot reach {bad[0]}{more}: the takes and --out must be "
                "paths every worker reaches (a shared filesystem; docs/batch.md)"
            )
    here = tracker_location()
    notes = []
    for worker, there in sorted(client.run(tracker_location).items()):
        if there != here:
            notes.append(f"worker {worker} imports tracker from {there}, this process from {here}")
    return notes


def write_batch_csv(path: Path, rows) -> None:
    """batch.csv (``BATCH_FIELDS``), atomically."""
    from tracker.util.atomic import write_text_atomic

    buf = io.StringIO()
    w = csv.DictWriter(buf, BATCH_FIELDS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in BATCH_FIELDS})
    write_text_atomic(path, buf.getvalue())


def read_batch_csv(path) -> list[dict]:
    """batch.csv's rows, as strings."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


class _BatchProgress:
    """Two bars on a terminal: takes finished, and frames tracked (totals as takes report)."""

    def __init__(self, n_takes: int, enabled: bool):
        from tracker.util.progress import progress_bar

        self.takes = progress_bar("takes", n_takes, enabled, unit="take")
        self.frames = progress_bar("frames", 0, enabled)
        self._done: dict[str, int] = {}
        self._total: dict[str, int] = {}
        self._lock = threading.Lock()

    def event(self, event) -> None:
        """A worker's report (Dask ``subscribe_topic`` handler: (time, message))."""
        msg = event[1] if isinstance(event, tuple) else event
        with self._lock:
            self._done[msg["take"]] = msg["done"]
            self._total[msg["take"]] = msg["total"]
            self.frames.total = sum(self._total.values())
            self.frames.update(sum(self._done.values()) - self.frames.n)

    def take_done(self) -> None:
        self.takes.update(1)

    def close(self) -> None:
        self.frames.close()
        self.takes.close()


def run_batch(
    root,
    out,
    *,
    options=None,
    frames: int | None = None,
    scheduler: str | None = None,
    n_workers: int | None = None,
    client=None,
    retries: int = 1,
    chunk: int | None = None,
    overlap: int | None = None,
    progress: bool = True,
    wait_s: float = 60.0,
    one_thread: bool = True,
    init: str | None = None,
) -> BatchReport:
    """Track every take under ``root`` into ``out`` on Dask (see the module).

    Args:
        root: the folder searched for takes (``find_takes``).
        out: the results' folder: ``out/<take>/`` per take, and ``out/batch.csv``.
        options: ``tracker.pipeline.track_take.RunOptions`` of every take (default: ``tracker track``'s, with
            one evidence thread, ``workers=1``: one take per core; docs/batch.md).
        frames: track only the first ``frames`` frames of each take.
        scheduler: address or scheduler file of an existing Dask cluster; None: a
            ``LocalCluster`` of ``n_workers`` processes (default one per core).
        client: an existing ``distributed.Client`` instead (e.g. of a dask-jobqueue cluster).
        retries: how many times a failed take (or chunk) is sent again before it is marked failed.
        chunk: track takes longer than this many frames in chunks, in parallel, stitched
            (``tracker.pipeline.chunks``; a video take's chunks get their frames as PNG files).
        overlap: frames each chunk tracks into the next (default ``tracker.pipeline.chunks.OVERLAP``).
        progress: progress bars on a terminal.
        wait_s: how long to wait for a first worker, seconds.
        one_thread: run OpenCV and the BLAS on one thread in each task (``tracker.util.threads``),
            right when a worker has one core per take; False: they keep one thread per core
            (a worker given several cores for one take). The results are the same either way.
        init: the start TRC's file name in each take folder (``--init truth.trc``); a take
            without it starts automatically (batch.csv's ``start`` says which). None: ``init.trc``.

    Raises:
        TrackerError: Dask is not installed, no worker joined, or a worker cannot reach a
            take or ``out`` (one line naming the worker and the path).
    """
    from tracker.pipeline.chunks import OVERLAP, finish_chunked, run_chunk_task
    from tracker.pipeline.options import RunOptions

    overlap = OVERLAP if overlap is None else overlap
    t0 = time.perf_counter()
    options = options or RunOptions(workers=1)
    root, out = Path(root).resolve(), Path(out).resolve()
    jobs = find_takes(root, out, init or INIT_TRC)
    if not jobs:
        raise FormatError(f"{root}: no take folder (a folder with images/ or videos/ and a calibration)")
    out.mkdir(parents=True, exist_ok=True)
    rows = {
        j.name: {
            "take": j.name,
            "status": "failed",
            "run": "",
            "attempts": 0,
            "start": j.start,
            "error": j.problem,
        }
        for j in jobs
        if j.problem
    }
    runnable = [j for j in jobs if not j.problem]
    csv_path = out / BATCH_CSV
    distributed = _dask()
    own = client is None
    cluster = None
    if own:
        client, cluster = connect(scheduler, n_workers)
    bars = None
    try:
        notes = _check_cluster(client, runnable, out, wait_s) if runnable else []
        bars = _BatchProgress(len(jobs), progress)
        try:
            client.subscribe_topic(PROGRESS_TOPIC, bars.event)
        except AttributeError:  # an old distributed: takes only
            pass
        attempts: dict[tuple[str, int | None], int] = {}
        pending: dict = {}
        plans: dict = {}  # chunked takes: their ChunkPlan
        waiting: deque = deque()  # (job, chunk index or None), not sent yet
        # this client's loop: the default client's may be another's (a test's, a notebook's)
        queue = distributed.as_completed(loop=client.loop)

        def submit(job: TakeJob, index: int | None = None) -> None:
            attempts[job.name, index] = attempts.get((job.name, index), 0) + 1
            if index is None:
                future = client.submit(run_take_task, job, options, frames, one_thread, pure=False)
            else:
                plan = plans[job.name]
                future = client.submit(run_chunk_task, job, index, plan.spans[index], options,
                                       plan.body_urdf(job, index), None, one_thread, pure=False)  # fmt: skip
            pending[future] = (job, index)
            queue.add(future)

        def send_waiting() -> None:
            # One task per worker thread, the next sent when one finishes: Dask would hand out
            # every task at once, two per single-threaded worker, so that a worker could get two
            # long takes while another ran two short ones (docs/batch.md, "What limits").
            while waiting and len(pending) < _worker_threads(client):
                job, index = waiting.popleft()
                if job.name not in rows:  # not a chunk of a take that already failed
                    submit(job, index)

        for job in runnable:
            plan = _plan(job, chunk, overlap, frames) if chunk else None
            if isinstance(plan, dict):  # the take cannot be planned: failed
                rows[job.name] = plan
            elif plan is None:
                waiting.append((job, None))
            elif plan.finished:
                rows[job.name] = _finished_row(job)
            else:
                plans[job.name] = plan
                # an automatic start's later chunks need chunk 0's body: sent once it is done
                waiting.extend((job, k) for k in (range(1) if plan.auto else range(len(plan.spans))))
        bars.takes.update(len(rows))
        send_waiting()
        for future in queue:
            job, index = pending.pop(future)
            if job.name in rows:  # a chunk of a take that already failed
                send_waiting()
                continue
            try:
                row = future.result()
            except Exception as exc:  # the task itself was lost (a worker died, ...)
                row = {"status": "error", "error": _one_line(exc), "time_s": 0.0}
            if row["status"] == "error" and attempts[job.name, index] <= retries:
                waiting.appendleft((job, index))
                send_waiting()
                continue
            if index == 0 and row["status"] != "error" and plans[job.name].auto:
                waiting.extendleft((job, k) for k in reversed(range(1, len(plans[job.name].spans))))
            send_waiting()
            if index is not None:
                plan = plans[job.name]
                if row["status"] == "error":
                    row = {"take": job.name, "start": job.start, "status": "error", "run": "",
                           "error": f"chunk {index} (frames {plan.spans[index][0]}-{plan.spans[index][1] - 1}): {row['error']}"}  # fmt: skip
                else:
                    plan.done[index] = row
                    if len(plan.done) < len(plan.spans):
                        continue
                    row = finish_chunked(job, plan)
                tries = [attempts[job.name, k] for k in range(len(plan.spans)) if (job.name, k) in attempts]
                row["attempts"] = max(tries)
            else:
                row["attempts"] = attempts[job.name, None]
            if row["status"] == "error":
                row["status"] = "failed"
            rows[job.name] = row
            bars.take_done()
            write_batch_csv(csv_path, [rows[n] for n in sorted(rows)])
        n_workers_seen = len(client.scheduler_info().get("workers", {}))
    finally:
        if bars is not None:
            bars.close()
        if own:
            client.close()
            if cluster is not None:
                cluster.close()
    ordered = tuple(rows[j.name] for j in jobs)
    write_batch_csv(csv_path, ordered)
    return BatchReport(ordered, csv_path, time.perf_counter() - t0, n_workers_seen, tuple(notes), init)


def _worker_threads(client) -> int:
    """The threads of the cluster's workers now (at least 1: tasks wait for a worker)."""
    workers = client.scheduler_info().get("workers", {})
    return max(1, sum(int(w.get("nthreads", 1)) for w in workers.values()))


def _plan(job: TakeJob, chunk: int, overlap: int, frames: int | None):
    """A take's ChunkPlan, None (one task), or its failed row when it cannot be planned."""
    from tracker.pipeline.chunks import plan_take

    try:
        return plan_take(job, chunk, overlap, frames)
    except TrackerError as exc:
        return {"take": job.name, "start": job.start, "status": "failed", "run": "", "attempts": 0,
                "error": _one_line(exc)}  # fmt: skip


def _finished_row(job: TakeJob) -> dict:
    """The row of a chunked take whose stitched result is complete (skipped)."""
    summary = json.loads((job.out_dir / "summary.json").read_text())
    seams = [s["worst_mm"] for s in summary.get("seams", [])]
    return {"take": job.name, "start": job.start, "status": "skipped", "run": "skipped", "attempts": 0,
            "frames": summary["frames"], "flagged_frames": summary["flagged_frames"],
            "rms_px": f"{summary['rms_px_mean']:.3f}", "fps": f"{summary['fps']:.2f}", "time_s": "0.0",
            "seam_mm": f"{max(seams):.1f}" if seams else ""}  # fmt: skip


def batch_report_lines(report: BatchReport, out: Path) -> list[str]:
    """A few lines saying what a batch did (batch.csv holds the numbers)."""
    rows = report.rows
    frames = sum(int(r.get("frames") or 0) for r in rows if r["status"] == "done")
    resumed = sum(1 for r in rows if str(r.get("run", "")).startswith("resumed"))
    lines = [
        f"batch: {len(rows)} takes on {report.workers} Dask workers in {report.wall_s:.1f} s: "
        f"{report.count('done')} tracked ({resumed} resumed, {frames} frames), "
        f"{report.count('skipped')} already finished (skipped), {report.count('failed')} failed",
    ]
    lines += [f"batch: failed: {r['take']}: {r.get('error', '')}" for r in rows if r["status"] == "failed"]
    lines += start_lines(rows, report.init)
    lines += [f"batch: warning: {n}" for n in report.warnings]
    lines.append(f"batch: results in {out}/<take>/, one row per take in {report.csv_path}")
    if report.count("failed"):
        lines.append("next: fix the failed takes and run the same command again (finished takes are skipped)")
    return lines
