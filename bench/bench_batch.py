"""Benchmark: ``tracker batch`` on a LocalCluster against the same takes tracked one after the other.

Four synthetic takes (the shipped clips walk and kick, two seeds each; 4 cameras 320x240, their
masks) are tracked in the same run: sequentially in this process (``track_take`` with
``tracker track``'s defaults; BLAS on its default threads, then on one thread through
threadpoolctl of the dev extra), then by ``run_batch`` on a LocalCluster of one single-threaded
worker per core (cluster start-up included; Dask runs BLAS on one thread). The speed-up is the
first sequential wall time over each; q.csv is compared with the sequential run on one BLAS
thread (the reproducible one).

    python bench/bench_batch.py [--takes 4] [--frames 40] [--workers N] [--out /tmp/bench_batch]
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import time
from pathlib import Path

from tracker.batch import run_batch
from tracker.run import RunOptions, track_take
from tracker.synth.clip import synthesise_take


def load() -> str:
    """The 1-minute load average and the number of cores."""
    return f"load {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--takes", type=int, default=4)
    p.add_argument("--frames", type=int, default=40)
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
    print(
        f"# {platform.node()} {platform.processor() or platform.machine()}, python {platform.python_version()}"
    )
    from threadpoolctl import threadpool_limits

    rows = []
    for blas in ("default", 1):
        print(f"# before sequential, BLAS {blas}: {load()}")
        t0 = time.perf_counter()
        with threadpool_limits(None if blas == "default" else blas):
            for take in takes:
                track_take(
                    take, out / f"seq_{blas}" / take.name, init_trc=take / "init.trc", options=RunOptions()
                )
        rows.append((f"sequential track_take, defaults, BLAS {blas} thread(s)", time.perf_counter() - t0,
                     "baseline" if blas == "default" else _same(out, "seq_1", takes)))  # fmt: skip
    for threads in (2,):
        print(f"# before batch, {threads} evidence threads: {load()}")
        report = run_batch(root, out / f"batch{threads}", options=RunOptions(workers=threads),
                           n_workers=args.workers, progress=False)  # fmt: skip
        rows.append((f"tracker batch, {report.workers} workers, --workers {threads}", report.wall_s,
                     _same(out, f"batch{threads}", takes)))  # fmt: skip
        print("# per take (s): " + ", ".join(f"{r['take']} {r['time_s']}" for r in report.rows))
    print(f"# after: {load()}")
    print(f"{'run':<52} {'wall s':>8} {'speed-up':>9}  q.csv vs the sequential run with BLAS on 1 thread")
    for name, wall, same in rows:
        print(f"{name:<52} {wall:8.1f} {rows[0][1] / wall:8.2f}x  {same}")


def _same(out: Path, folder: str, takes) -> str:
    same = [
        (out / folder / t.name / "q.csv").read_bytes() == (out / "seq_1" / t.name / "q.csv").read_bytes()
        for t in takes
    ]
    return "byte-identical" if all(same) else f"differs in {len(same) - sum(same)} of {len(same)}"


if __name__ == "__main__":
    main()
