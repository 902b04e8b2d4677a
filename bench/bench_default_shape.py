"""Benchmark: the default options (the shape calibrated, used when it gains) against no
calibration on two bodies not ours: capsules (round cones; 5 irregular cameras with distortion,
no masks, the walk on a body with radii +-20 % and lengths +-5 %) and a heavier person (our
cones with every radius x1.25, 4 cameras). Tracked from the truth's first frame, 320 x 240,
MPJPE against the rendered body's keypoints; the same takes as ``bench_calibrate.make_take``.

    python bench/bench_default_shape.py [--seeds 1,2] [--frames 40] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
import warnings
from pathlib import Path

from bench_calibrate import make_take, mpjpe

from tracker.body import Body
from tracker.body.shape import ShapeSpace
from tracker.camera.rig import Rig
from tracker.ik.subject import fit_sequence
from tracker.io.trc import read_trc
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import track_take
from tracker.synth.clip import shipped_clip
from tracker.synth.scene import SynthOptions
from tracker.synth.writer import write_synthetic_take


def heavier_take(out: Path, frames: int, seed: int) -> None:
    """The walk on the clip-scaled body with every cone's radii x1.25, 4 cameras 320 x 240."""
    trc = read_trc(shipped_clip("walk"))
    n = min(frames, trc.points.shape[0])
    trc = trc.first(n)
    clip_body, _, _ = fit_sequence(Body.from_urdf(), trc, restart=None)
    space = ShapeSpace(clip_body)
    x = space.ones()
    x[: space.n_radii] = 1.25
    true = space.body(x)
    _, qs, _ = fit_sequence(true, trc, scale=False, restart=None)
    opts = SynthOptions(noise_sigma=2.0, seed=seed)
    write_synthetic_take(out, true, qs, Rig.ring(4, (320, 240)), rate=trc.rate, options=opts, overwrite=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--keep", default=None)
    args = ap.parse_args()
    print(
        f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    )
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.keep or tmp)
        work.mkdir(parents=True, exist_ok=True)
        for seed in (int(s) for s in args.seeds.split(",")):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                cap = work / f"capsules_{seed}"
                if not (cap / "take.json").is_file():
                    make_take(
                        cap, "walk", args.frames, 5, seed, renderer="capsules", rig="irregular", masks=False
                    )
                heavy = work / f"heavier_{seed}"
                if not (heavy / "take.json").is_file():
                    heavier_take(heavy, args.frames, seed)
            for name, take in ((f"capsules {seed}, 5 irregular, distortion, no masks", cap),
                               (f"heavier x1.25 {seed}, 4 cameras", heavy)):  # fmt: skip
                row = {"take": name}
                for mode, options in (
                    ("no calibration", RunOptions(calibrate="off")),
                    ("default", RunOptions()),
                ):
                    out = work / f"out_{take.name}_{mode.replace(' ', '_')}"
                    t0 = time.perf_counter()
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        summary = track_take(
                            take, out, init_trc=take / "truth.trc", options=options, force=True
                        )
                    row[mode] = mpjpe(out, read_trc(take / "truth.trc"))
                    row[f"{mode} flagged"] = f"{summary['flagged_frames']} / {summary['frames']}"
                    row[f"{mode} s"] = time.perf_counter() - t0
                    if mode == "default":
                        cal = json.loads((out / "run.json").read_text()).get("calibration", {})
                        row["gain"], row["adopted"] = cal.get("gain"), cal.get("adopted")
                        row["cal_s"] = cal.get("seconds_total")
                rows.append(row)
                print(row, flush=True)
    print()
    print(
        "| take | MPJPE no calibration | MPJPE default | flagged (default) | shape gain | used | calibration s | run s (default) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['take']} | {r['no calibration']:.1f} mm | {r['default']:.1f} mm | {r['default flagged']} | "
              f"{100 * (r['gain'] or 0):.0f}% | {'yes' if r['adopted'] else 'no'} | {r['cal_s']} | {r['default s']:.0f} |")  # fmt: skip
    print(
        "\nMPJPE: mean over frames and keypoints, mm; tracked from the truth's first frame (the init TRC scales the lengths)."
    )


if __name__ == "__main__":
    main()
