"""Benchmark: the tracker on realistic bodies it did not design (skinned meshes in motion).

For every mesh motion (the shipped ones, ``tracker/data/meshes``, and any ``.npz`` given), a take
is rendered (``tracker.synth.mesh_take``: the scene, noise and background frames of our
synthetic takes, the mesh skeleton's joints as truth) into a rig, and tracked from the truth's
first frame (IK with subject scaling) on background-subtracted silhouettes, twice: with the
default options (the subject's shape calibrated, used when it gains), and without calibration. The table
gives per run the MPJPE, the offset-free MPJPE (each keypoint's mean offset in its body frame
removed), the floor (our body fitted by IK onto the true joints: the joint-definition offset,
raw and offset-free), the share of flagged frames and the fps. Everything in one run.

    python bench/bench_mesh.py [--meshes walk_female_shirt kick_tall_thin extra.npz ...]
                               [--rig ring6|irregular5] [--frames N] [--size 640x480]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path

from tracker.body import Body
from tracker.io.results import read_results
from tracker.io.trc import read_trc
from tracker.pipeline.evaluation import evaluate_run
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import track_take
from tracker.synth.mesh_take import SHIPPED_MESHES, synthesise_mesh_take
from tracker.synth.rigs import irregular_rig
from tracker.util.sizes import parse_size


def two_sided(options: RunOptions, weight: float) -> RunOptions:
    """``options`` with the image->model silhouette term at ``weight`` (``SolverOptions``)."""
    solver = replace(options.tracker.solver, silhouette_weight=weight)
    return replace(options, tracker=replace(options.tracker, solver=solver))


def modes(weight: float | None, shifts: bool = False) -> dict[str, RunOptions]:
    """The option sets compared: without calibration, the default (the shape calibrated, used
    when it gains) and with ``weight`` the default two-sided; with ``shifts`` the default whose
    calibration fits the cone shifts too."""
    out = {"no calibration": RunOptions(calibrate="off"), "default": RunOptions()}
    if weight:
        out[f"default + two-sided {weight:g}"] = two_sided(RunOptions(), weight)
    if shifts:
        out["default + shifts"] = RunOptions(calibrate_shifts=True)
    return out


def run_mesh(mesh: str, rig: str, size, frames: int | None, work: Path, weight: float | None,
             shifts: bool = False) -> list[dict]:  # fmt: skip
    take = work / f"take_{Path(mesh).stem}_{rig}"
    kw = dict(size=size, frames=frames, progress=False)
    if rig == "irregular5":
        calib = work / "irregular5.toml"
        irregular_rig(size=size).save(calib)
        kw["rig_path"] = calib
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        info = synthesise_mesh_take(mesh, take, **kw)
    truth = read_trc(take / "truth.trc")
    rows = []
    for k, (mode, options) in enumerate(modes(weight, shifts).items()):
        out = work / f"out_{Path(mesh).stem}_{rig}_{k}"
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            summary = track_take(take, out, init_trc=take / "truth.trc", options=options)
        wall = time.perf_counter() - t0
        results = read_results(out)
        ev = evaluate_run(results, truth, body=Body.from_urdf(out / "body.urdf"), floor=True)
        rows.append(
            {
                "mesh": Path(mesh).stem,
                "height": info.get("height_m"),
                "mode": mode,
                "frames": ev.frames,
                "mpjpe": ev.mpjpe_mm,
                "offset_free": ev.offset_free_mpjpe_mm,
                "floor": ev.floor_mpjpe_mm,
                "floor_free": ev.floor_offset_free_mm,
                "lost": ev.lost_frames,
                "flagged": ev.flagged_frames / max(ev.frames, 1),
                "fps": summary.get("fps"),
                "wall_s": wall,
            }
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", nargs="+", default=list(SHIPPED_MESHES))
    ap.add_argument("--rig", choices=["ring6", "irregular5"], default="ring6")
    ap.add_argument("--size", type=parse_size, default=(640, 480))
    ap.add_argument("--frames", type=int, default=None, help="first N frames of each mesh motion")
    ap.add_argument("--keep", default=None, help="folder to keep the takes and results in")
    ap.add_argument(
        "--two-sided",
        type=float,
        default=None,
        metavar="WEIGHT",
        help="also run with the image->model silhouette term at this weight",
    )
    ap.add_argument("--shifts", action="store_true", help="also run with the cone shifts calibrated")
    args = ap.parse_args()
    print(
        f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    )
    print(f"settings: rig {args.rig}, {args.size[0]}x{args.size[1]}, frames {args.frames or 'all'}, "
          "--init from the truth's first frame, background subtraction")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.keep or tmp)
        work.mkdir(parents=True, exist_ok=True)
        rows = [
            r
            for mesh in args.meshes
            for r in run_mesh(mesh, args.rig, args.size, args.frames, work, args.two_sided, args.shifts)
        ]
    print()
    print(
        "| mesh | height | options | frames | MPJPE | offset-free | floor (offset-free) | lost (> 30 mm) | flagged | fps |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        h = f"{r['height']:.2f} m" if r["height"] else "?"
        print(f"| {r['mesh']} | {h} | {r['mode']} | {r['frames']} | {r['mpjpe']:.1f} mm | "
              f"{r['offset_free']:.1f} mm | {r['floor']:.1f} ({r['floor_free']:.1f}) mm | {r['lost']} | "
              f"{100 * r['flagged']:.0f}% | {r['fps']:.1f} |")  # fmt: skip
    print(
        "\nfloor: our default body fitted by IK onto the mesh's true joints at every frame (lengths "
        "scaled); offset-free: each keypoint's mean error in its own body frame removed."
    )


if __name__ == "__main__":
    main()
