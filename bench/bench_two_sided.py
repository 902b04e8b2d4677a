"""Benchmark: the image->model silhouette term and the shape calibration on our own renders.

For every clip (the shared ones when ``../shared/data/motions`` is there, else the shipped walk
and kick), a take is synthesised (6 cameras 640x480, noise, background subtraction) and tracked
from the truth's first frame with four option sets (``option_sets``): without calibration, the
default (calibrated; the shape used when it gains), the calibration forced, and the default
with ``silhouette_weight=W``. The matched body must not lose anything (the own-renderer clips
within +0.3 mm of no calibration): this is the table that decides the defaults. The q.csv of
the default and of no calibration are compared byte for byte. Prints the machine and a Markdown table of MPJPE (mm) per clip.

    python bench/bench_two_sided.py [--clips walk run ...] [--weight 1] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import warnings
from pathlib import Path

from bench_mesh import two_sided
from bench_tracking import clip_path, default_clips

from tracker.io.qcsv import read_q_csv
from tracker.io.results import read_results
from tracker.io.trc import read_trc
from tracker.pipeline.evaluation import evaluate_run
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import track_take
from tracker.synth.clip import synthesise_take


def option_sets(weight: float) -> dict[str, RunOptions]:
    """The option sets compared, by column name: without calibration (the default before
    calibration was), the default (calibrated, the shape used when it gains), the calibrated
    shape forced, and the default two-sided."""
    off, cal = RunOptions(calibrate="off"), RunOptions(calibrate="on")
    return {"no calibration": off, "default": RunOptions(), "calibration forced": cal,
            f"default + two-sided {weight:g}": two_sided(RunOptions(), weight)}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clips", nargs="+", default=default_clips())
    ap.add_argument("--weight", type=float, default=1.0, help="silhouette_weight of the two-sided columns")
    ap.add_argument("--keep", default=None, help="folder to keep the takes and results in")
    args = ap.parse_args()
    print(
        f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    )
    sets = option_sets(args.weight)
    table, same = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.keep or tmp)
        for clip in args.clips:
            take = work / f"take_{clip}"
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                if not (take / "take.json").is_file():
                    synthesise_take(clip_path(clip), take, cameras=6, size=(640, 480))
                truth, truth_q = read_trc(take / "truth.trc"), read_q_csv(take / "truth_q.csv")
                for k, (name, options) in enumerate(sets.items()):
                    out = work / f"out_{clip}_{k}"
                    track_take(take, out, init_trc=take / "truth.trc", options=options, force=True)
                    table[clip, name] = evaluate_run(read_results(out), truth, truth_q).mpjpe_mm
                same[clip] = (work / f"out_{clip}_0" / "q.csv").read_bytes() == (
                    work / f"out_{clip}_1" / "q.csv"
                ).read_bytes()
            print(clip, " ".join(f"{table[clip, n]:.2f}" for n in sets), flush=True)
    print()
    print("| clip | " + " | ".join(sets) + " | default's q.csv = no calibration's |")
    print("|---|" + "---|" * (len(sets) + 1))
    for clip in args.clips:
        print(
            f"| {clip} | "
            + " | ".join(f"{table[clip, n]:.2f}" for n in sets)
            + f" | {'yes' if same[clip] else 'no'} |"
        )
    print("\nMPJPE, mm, against the rendered body's keypoints; tracked from the truth's first frame.")


if __name__ == "__main__":
    main()
