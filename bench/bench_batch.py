"""Benchmark: ``tracker batch`` on a LocalCluster against the same takes tracked one after the other.

Four synthetic takes (the shipped clips walk and kick, two seeds each; 4 cameras 320x240, their
masks) are tracked, ``--repeat`` rounds, each running the four in turn, the order rotated from
round to round (medians reported, each ratio also per round):

- sequentially in this process (``track_take`` with ``tracker track``'s defaults, imports
  already paid: the fastest sequential run there is), and as four ``tracker track`` commands
  (what a user runs without the batch: each process pays its imports and loads the kernels);
- by ``run_batch`` on a new LocalCluster of one worker per core (cluster start and the
  workers' imports included), with the batch's defaults (each task single-threaded: OpenCV and
  BLAS on one thread, one evidence thread), and with the previous defaults (2 evidence threads,
  OpenCV on one thread per core: ``one_thread=False``).

First it measures what the cores give two CPU-bound processes at once (a pure-Python loop,
alone then two at once: 2.00x on two free cores). Before each run the bench samples how busy the cores are (``/proc/stat`` over 1 s, nothing of
the bench running), and during each run how many cores the other processes used (the cores'
busy time from ``/proc/stat`` less this run's own CPU time, workers included, over the wall
time): on a shared machine that says which figures to trust. Every q.csv is compared with the
first sequential run's.

    python bench/bench_batch.py [--takes 4] [--frames 40] [--repeat 3] [--out /tmp/bench_batch]
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

from tracker.pipeline.batch import run_batch
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import track_take
from tracker.synth.clip import synthesise_take


def _cores_busy_s() -> float:
    """CPU seconds all the cores have been busy (every process's), from /proc/stat."""
    with open("/proc/stat") as f:
        user, nice, system = (int(v) for v in f.readline().split()[1:4])
    return (user + nice + system) / os.sysconf("SC_CLK_TCK")


def _own_cpu_s() -> float:
    """CPU seconds of this process and of its finished children (the batch's workers)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def busy_percent(seconds: float = 1.0) -> float:
    """How busy all the cores are over ``seconds`` (every process's), percent."""
    b0 = _cores_busy_s()
    time.sleep(seconds)
    return 100.0 * (_cores_busy_s() - b0) / (seconds * (os.cpu_count() or 1))


_SPIN = "s = 0\nfor i in range(12_000_000):\n    s += i * i"


def capacity(n: int) -> str:
    """What ``n`` CPU-bound processes at once get from the cores: a pure-Python loop run
    alone, then ``n`` at once; the throughput of the ``n`` over one's, and the others' load."""
    walls, others = [], []
    for count in (1, n):
        b0, c0, t0 = _cores_busy_s(), _own_cpu_s(), time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", _SPIN]) for _ in range(count)]
        for proc in procs:
            proc.wait()
        walls.append(time.perf_counter() - t0)
        others.append(max(0.0, _cores_busy_s() - b0 - (_own_cpu_s() - c0)) / walls[-1])
    return (f"{n} CPU-bound processes at once: {n * walls[0] / walls[1]:.2f}x the throughput of one "
            f"({walls[1]:.2f} s against {walls[0]:.2f} s; other processes {others[0]:.2f} / {others[1]:.2f} cores)")  # fmt: skip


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
    print(f"# {capacity(args.workers or os.cpu_count() or 1)}")
    runs = {
        "sequential track_take, tracker track's defaults": None,
        "sequential, one `tracker track` process per take": "cli",
        "tracker batch, defaults (1 thread per task)": (RunOptions(workers=1), True),
        "tracker batch, previous (2 evidence threads, OpenCV 2)": (RunOptions(workers=2), False),
    }
    walls: dict[str, list[float]] = {name: [] for name in runs}
    same: dict[str, set[str]] = {name: set() for name in runs}
    shares: dict[str, list[float]] = {name: [] for name in runs}
    for rep in range(args.repeat):
        order = list(runs)[rep % len(runs) :] + list(runs)[: rep % len(runs)]  # no run always first
        for name in order:
            batch = runs[name]
            folder = out / f"r{rep}_{list(runs).index(name)}"
            print(f"# round {rep + 1}, {name}: {machine()}", flush=True)
            busy0, own0 = _cores_busy_s(), _own_cpu_s()
            if batch is None:
                t0 = time.perf_counter()
                for take in takes:
                    track_take(take, folder / take.name, init_trc=take / "init.trc", options=RunOptions())
                wall, per = time.perf_counter() - t0, ""
            elif batch == "cli":
                t0 = time.perf_counter()
                for take in takes:
                    cmd = [
                        "track",
                        str(take),
                        "--init",
                        str(take / "init.trc"),
                        "--out",
                        str(folder / take.name),
                    ]
                    subprocess.run(
                        [sys.executable, "-m", "tracker.cli", *cmd, "--quiet"],
                        check=True,
                        stdout=subprocess.DEVNULL,
                    )
                wall, per = time.perf_counter() - t0, ""
            else:
                report = run_batch(root, folder, options=batch[0], one_thread=batch[1], n_workers=args.workers,
                                   progress=False)  # fmt: skip
                wall = report.wall_s
                per = ", ".join(f"{r['take']} {r['time_s']}" for r in report.rows)
            own, others = _own_cpu_s() - own0, _cores_busy_s() - busy0
            others = max(0.0, others - own) / wall  # cores the other processes used meanwhile
            walls[name].append(wall)
            shares[name].append(others)
            same[name].add(_same(folder, out / "r0_0", takes))
            print(f"#   {wall:.1f} s, this run {own:.1f} CPU s, other processes {others:.2f} cores"
                  + (f" (per take in its worker, s: {per})" if per else ""), flush=True)  # fmt: skip
    print(f"# after: load {os.getloadavg()[0]:.2f}")
    base = walls[next(iter(runs))]
    print(
        f"{'run':<56} {'median s':>9} {'speed-up':>9}  {'per round':<20} {'others (cores)':<18} q.csv vs sequential"
    )
    for name, w in walls.items():
        rounds = " ".join(f"{b / x:.2f}" for b, x in zip(base, w, strict=True))
        others = " ".join(f"{x:.2f}" for x in shares[name])
        print(f"{name:<56} {statistics.median(w):9.1f} {statistics.median(base) / statistics.median(w):8.2f}x"
              f"  {rounds:<20} {others:<18} {', '.join(sorted(same[name]))}")  # fmt: skip


def _same(folder: Path, reference: Path, takes) -> str:
    same = [
        (folder / t.name / "q.csv").read_bytes() == (reference / t.name / "q.csv").read_bytes() for t in takes
    ]
    return "byte-identical" if all(same) else f"differs in {len(same) - sum(same)} of {len(same)}"


if __name__ == "__main__":
    main()
