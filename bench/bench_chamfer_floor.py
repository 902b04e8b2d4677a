"""Benchmark: the chamfer residual at the *true* pose, the paper's map against the signed one.

The RMS chamfer distance a fit can reach is bounded below by what the evidence reads at the
true pose: pixel quantisation, segmentation noise and the model's end caps. For synthetic takes
(6 cameras 640x480, noise, background subtraction) this evaluates the frame solver's residuals
at the rendered body's true configuration (every N-th frame), with the paper's map
``D = DT(not S) + DT(not E)`` and with the sub-pixel signed map, and prints RMS, median and
90th percentile of |residual| at the visible contour points.

    python bench/bench_chamfer_floor.py [--work bench_out/tracking] [--clips walk ...] [--every 6]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from bench_tracking import clip_path  # the shared clips, or the package's copies

from tracker.body import Body
from tracker.evidence.builder import EvidenceBuilder
from tracker.evidence.evidence import EvidenceOptions
from tracker.fit.solver import FrameSolver
from tracker.io.qcsv import read_q_csv
from tracker.io.take import open_take
from tracker.synth.clip import synthesise_take


def residuals(take: Path, subpixel: bool, every: int) -> np.ndarray:
    body = Body.from_urdf(take / "truth_body.urdf")
    opened = open_take(take)
    rig, frames = opened.rig, opened.frames
    _, qt, _ = read_q_csv(take / "truth_q.csv")
    builder = EvidenceBuilder.from_take(frames, options=EvidenceOptions(subpixel=subpixel), use_masks=False)
    solver = FrameSolver(body, rig)
    out = []
    for f in range(0, len(qt), every):
        ev = builder.take_frame(frames, f)
        out.append(solver.evaluate(qt[f], [ev[n] for n in rig.names], qt[f]).r)
    builder.close()
    frames.close()
    return np.abs(np.concatenate(out))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--work", default="bench_out/tracking", help="folder of <clip>/take (made if missing)"
    )
    parser.add_argument("--clips", nargs="+", default=["walk", "run", "kick", "punch", "dance_a"])
    parser.add_argument("--every", type=int, default=6)
    args = parser.parse_args()
    print("# bench_chamfer_floor: |residual| px at the true pose, visible contour points, every "
          f"{args.every}th frame, background subtraction")  # fmt: skip
    print(f"{'clip':<8} {'points':>7} | {'paper RMS':>9} {'median':>7} {'p90':>6} | {'signed RMS':>10} {'median':>7} {'p90':>6}")  # fmt: skip
    for clip in args.clips:
        take = Path(args.work) / clip / "take"
        if not (take / "truth_q.csv").is_file():
            synthesise_take(clip_path(clip), take, cameras=6, size=(640, 480), noise=3.0, seed=1)
        cells = []
        for subpixel in (False, True):
            r = residuals(take, subpixel, args.every)
            cells.append((len(r), np.sqrt(np.mean(r**2)), np.median(r), np.quantile(r, 0.9)))
        (n, *paper), (_, *signed) = cells
        print(f"{clip:<8} {n:7d} | {paper[0]:9.2f} {paper[1]:7.2f} {paper[2]:6.2f} | "
              f"{signed[0]:10.2f} {signed[1]:7.2f} {signed[2]:6.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
