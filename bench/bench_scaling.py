"""Benchmark: how the tracker's cost grows, stage by stage.

On synthetic takes of the walk clip (sensor noise, background subtraction, frames decoded in
memory beforehand), the per-frame median of each stage: evidence (silhouettes, edges, chamfer
maps), contours (every ``extremal_contours`` call of the fit), solve (the rest of the fit:
sampling, normal equations, steps, checks) and the lost-limb search (per call), against

- the number of cameras (a ring of 2, 4, 6, 8, 12 at 640x480),
- the image size (6 x 640x480; 4 x 1920x1080 at the automatic processing scale, 960x540),
- the samples per contour line (6 cameras 640x480),

and the process's RSS against the number of frames tracked (the take played forward and
backward). Every case is first run on 2 frames: a camera count met for the first time compiles
the residual kernel's version for it then (~1.5 s, once per machine: Numba's cache keeps it),
so the timed run measures the steady state. Both contour backends can be measured
(``--backends numba numpy``), in turn on the same frames.

    python bench/bench_scaling.py [--frames 20] [--cameras 2 4 6 8 12] [--samples 6 12 20 30]
        [--length 400] [--backends numba]
"""

from __future__ import annotations

import argparse
import os
import platform
from pathlib import Path

import numpy as np
from bench_tracking import clip_path, stages_in_memory

from tracker.fit.solver import SolverOptions
from tracker.synth.clip import synthesise_take


def rss_mb() -> float:
    """Resident set size of this process, MB (``/proc/self/status``)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return float(line.split()[1]) / 1024.0
    return float("nan")


def take(root: Path, cameras: int, size: tuple[int, int], frames: int) -> Path:
    path = root / f"walk_{cameras}x{size[0]}x{size[1]}_{frames}"
    if not (path / "truth_q.csv").is_file():
        synthesise_take(clip_path("walk"), path, cameras=cameras, size=size, frames=frames, noise=3.0, seed=1)
    return path


def dominant(r: dict) -> str:
    stages = {"evidence": r["evidence_ms"], "contours": r["contours_ms"], "solve": r["solve_ms"]}
    return max(stages, key=stages.get)


def measured(*args, **kwargs) -> dict:
    """``stages_in_memory(*args, **kwargs)`` after a 2-frame warm-up (kernels compiled or loaded)."""
    stages_in_memory(*args, **{**kwargs, "length": 2})
    return stages_in_memory(*args, **kwargs)


def row(label: str, backend: str, r: dict) -> str:
    return (f"{label:<28} {backend:<6} {r['fps']:6.1f} {r['evidence_ms']:8.1f} {r['contours_ms']:8.1f} "
            f"{r['solve_ms']:6.1f} {r['fit_ms']:6.1f} {r['searches']:8d} {r['search_ms']:7.0f}  {dominant(r)}")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20, help="frames of each take")
    parser.add_argument("--cameras", type=int, nargs="+", default=[2, 4, 6, 8, 12])
    parser.add_argument("--samples", type=int, nargs="+", default=[6, 12, 20, 30])
    parser.add_argument("--length", type=int, default=400, help="frames tracked for the RSS column (0: skip)")
    parser.add_argument("--hd", action=argparse.BooleanOptionalAction, default=True)
    parser.add_argument("--backends", nargs="+", choices=("numba", "numpy"), default=["numba"])
    parser.add_argument("--work", default="bench_out/scaling")
    args = parser.parse_args()
    root = Path(args.work)
    print("# bench_scaling")
    print(f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cpus, "
          f"python {platform.python_version()}, numpy {np.__version__}; load average "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())}")  # fmt: skip
    print(f"settings: walk, {args.frames} frames, noise sigma 3, background subtraction, frames in memory, "
          "evidence workers 2; per-frame medians in ms, search per call")  # fmt: skip
    header = (f"{'case':<28} {'contours':<6} {'fps':>6} {'evidence':>8} {'contours':>8} {'solve':>6} "
              f"{'fit':>6} {'searches':>8} {'search':>7}  dominant")  # fmt: skip
    t = take(root, 6, (640, 480), args.frames)
    for b in args.backends:  # warm-up: compiled kernels loaded, pools started
        stages_in_memory(t, b, length=3)
    print()
    print(header)
    for n in args.cameras:
        t = take(root, n, (640, 480), args.frames)
        for b in args.backends:
            print(row(f"{n} cameras 640x480", b, measured(t, b)), flush=True)
    if args.hd:
        t = take(root, 4, (1920, 1080), args.frames)
        for b in args.backends:
            print(row("4 cameras 1920x1080, auto", b, measured(t, b, image_scale="auto")), flush=True)
    t = take(root, 6, (640, 480), args.frames)
    for s in args.samples:
        for b in args.backends:
            r = measured(t, b, solver=SolverOptions(samples_per_line=s))
            print(row(f"6 x 640x480, {s} samples/line", b, r), flush=True)
    if args.length:
        marks = {}

        def mark(k: int) -> None:
            if (k + 1) in (1, 25, 50, 100, 200, 400, 700, 1000) or k + 1 == args.length:
                marks[k + 1] = rss_mb()

        r = stages_in_memory(t, args.backends[0], length=args.length, on_frame=mark)
        print()
        print(f"RSS against frames tracked (6 x 640x480, the take played forward and backward, "
              f"{args.backends[0]}): " + ", ".join(f"{k}: {v:.0f} MB" for k, v in sorted(marks.items()))
              + f"; {r['fps']:.1f} fps")  # fmt: skip
    print(f"load average after {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
