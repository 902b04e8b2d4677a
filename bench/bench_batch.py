"""Benchmark: ``tracker batch`` on a LocalCluster against the same takes tracked one after the other.

Four synthetic takes (the shipped clips walk and kick, two seeds each; 4 cameras 320x240, their
masks) are tracked, ``--repeat`` rounds, each running the three in turn, the order rotated from
round to round (medians reported, each ratio also per round):

- sequentially in this process (``track_take`` with ``tracker track``'s defaults, imports
  already paid: the fastest sequential run there is);
- by ``run_batch`` on a new LocalCluster of one worker per core (cluster start and the
  workers' imports included), with the batch's defaults (each task single-threaded: OpenCV and
  BLAS on one thread, one evidence thread), and with the previous defaults (2 evidence threads,
  OpenCV on one thread per core: ``one_thread=False``).

Before each run the bench samples how busy the cores are (``/proc/stat`` over 1 s: other
processes' load, since nothing of the bench runs then). Every q.csv is compared with the
first sequential run's.

    python bench/bench_batch.py [--takes 4] [--frames 40] [--repeat 3] [--out /tmp/bench_batch]
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import statistics
import time
from pathlib import Path

from tracker.batch import run_batch
from tracker.run import RunOptions, track_take
from tracker.synth.clip import synthesise_take


def busy_percent(seconds: float = 1.0) -> float:
    """How busy all the cores are over ``seconds`` (every process's), percent."""

    def sample():
        with open("/proc/stat") as f:
            user, nice, system, idle, iowait = (int(v) for v in f.readline().split()[1:6])
        return user + nice + system, idle + iowait

    b0, i0 = sample()
    time.sleep(seconds)
    b1, i1 = sample()
    return 100.0 * (b1 - b0) / max(1, (b1 - b0) + (i1 - i0))


def machine() -> str:
    return f"load {os.getloadavg()[0]:.2f}, cores {busy_percent():.0f}% busy before"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--takes", type=int, default=4)
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--workers", type=int, default=None, help="LocalCluster workers (default: one per core)")
    p.add_argument("--out", default="/tmp/bench_batch")
    args = p.parse_args()
    out = Path(args.out)
    shutil.rmtree(out, ignore_errors=True)
    root = out / "takes"
    for k in range(args.takes):
        clip = ("walk", "kick")[k % 2]
        take = root / f"{clip}_{k}"
        synthesise_take(clip, take, cameras=4, size=(320, 240), frames=args.frames, seed=k)
        shutil.copy(take / "truth.trc", take / "init.trc")
    takes = sorted(p for p in root.iterdir() if p.is_dir())
    print(f"# bench_batch: {args.takes} takes x {args.frames} frames, 4 cameras 320x240, masks")
    print(f"# {platform.node()} {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}")  # fmt: skip
    runs = {
        "sequential track_take, tracker track's defaults": None,
        "tracker batch, defaults (1 thread per task)": (RunOptions(workers=1), True),
        "tracker batch, previous (2 evidence threads, OpenCV 2)": (RunOptions(workers=2), False),
    }
    walls: dict[str, list[float]] = {name: [] for name in runs}
    same: dict[str, set[str]] = {name: set() for name in runs}
    for rep in range(args.repeat):
        order = list(runs)[rep % len(runs) :] + list(runs)[: rep % len(runs)]  # no run always first
        for name in order:
            batch = runs[name]
            folder = out / f"r{rep}_{list(runs).index(name)}"
            print(f"# round {rep + 1}, {name}: {machine()}", flush=True)
            if batch is None:
                t0 = time.perf_counter()
                for take in takes:
                    track_take(take, folder / take.name, init_trc=take / "init.trc", options=RunOptions())
                wall, per = time.perf_counter() - t0, ""
            else:
                report = run_batch(root, folder, options=batch[0], one_thread=batch[1], n_workers=args.workers,
                                   progress=False)  # fmt: skip
                wall = report.wall_s
                per = ", ".join(f"{r['take']} {r['time_s']}" for r in report.rows)
            walls[name].append(wall)
            same[name].add(_same(folder, out / "r0_0", takes))
            print(f"#   {wall:.1f} s" + (f" (per take in its worker, s: {per})" if per else ""), flush=True)
    print(f"# after: load {os.getloadavg()[0]:.2f}")
    base = walls[next(iter(runs))]
    print(f"{'run':<56} {'median s':>9} {'speed-up':>9}  {'per round':<24} q.csv vs sequential")
    for name, w in walls.items():
        rounds = " ".join(f"{b / x:.2f}" for b, x in zip(base, w, strict=True))
        print(f"{name:<56} {statistics.median(w):9.1f} {statistics.median(base) / statistics.median(w):8.2f}x"
              f"  {rounds:<24} {', '.join(sorted(same[name]))}")  # fmt: skip


def _same(folder: Path, reference: Path, takes) -> str:
    same = [
        (folder / t.name / "q.csv").read_bytes() == (reference / t.name / "q.csv").read_bytes() for t in takes
    ]
    return "byte-identical" if all(same) else f"differs in {len(same) - sum(same)} of {len(same)}"


if __name__ == "__main__":
    main()
