"""Time ``tracker cameras`` on a 4-camera calibration of 200 board frames, and say how close it
gets to the true rig.

The folder is rendered once (not timed): four cameras of ``tracker.synth.rigs.irregular_rig``
(3.4-4.6 m from the centre, lens distortion) at ``--size``, a ChArUco board (7 x 5 squares of
15 cm, 11 cm markers, DICT_4X4_50) waved near the centre for ``--frames`` frames, mostly facing
between two cameras, sometimes towards one only or away from all. Timed, each ``--runs`` times
(the median printed, with min and max):

- ``intrinsics``: ``run_intrinsics`` on that folder (every frame's detection, 40 views chosen,
  the fit), per camera;
- ``extrinsics --intrinsics``: ``run_extrinsics`` with those intrinsics kept (detection, PnP,
  the bundle adjustment, the report and the picture);
- ``extrinsics``: the same fitting the intrinsics from the views too.

Accuracy: the recovered rig against the true one after the best rigid alignment (camera 0's
own frame is arbitrary), camera centres in mm and rotations in degrees; focal lengths in %.

    python bench/bench_camera_calibration.py [--frames 200] [--size 1280x720] [--runs 3]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from tracker.camera.boards import CharucoBoard
from tracker.camera.rig import Rig
from tracker.pipeline.camera_calibration import run_extrinsics, run_intrinsics
from tracker.synth.board_images import board_facing, write_board_folder
from tracker.synth.rigs import irregular_rig
from tracker.util.sizes import parse_size

BOARD = CharucoBoard.from_text("7x5", 0.15, 0.11, "DICT_4X4_50")


def placements(rig: Rig, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    az = np.sort([np.arctan2(c.center[1], c.center[0]) for c in rig])
    between = (az + np.r_[az[1:], az[0] + 2 * np.pi]) / 2
    out = []
    for k in range(n):
        a = between[k % len(az)] + rng.uniform(-0.25, 0.25) if k % 5 else rng.uniform(0, 2 * np.pi)
        centre = np.array([0.0, 0.0, 0.9]) + rng.uniform(-0.5, 0.5, 3)
        out.append(board_facing(BOARD, centre, [np.cos(a), np.sin(a)], rng.uniform(-0.35, 0.35, 3)))
    return out


def rig_errors(got: Rig, true: Rig) -> tuple[float, float, float, float]:
    """Largest camera-centre error (mm) and rotation error (deg) after the best rigid alignment,
    the largest focal-length error (%) and principal-point error (px)."""
    ref = true[0]
    C_true = np.array([ref.R @ (c.center - ref.center) for c in true])
    R_true = [c.R @ ref.R.T for c in true]
    g0 = got[0]
    C = np.array([g0.R @ (c.center - g0.center) for c in got])
    R = [c.R @ g0.R.T for c in got]
    a, b = C - C.mean(axis=0), C_true - C_true.mean(axis=0)
    U, _, Vt = np.linalg.svd(a.T @ b)
    A = (U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt).T
    mm = 1000 * np.linalg.norm(a @ A.T - b, axis=1).max()
    deg = max(
        np.degrees(np.linalg.norm(Rotation.from_matrix(r @ A.T @ rt.T).as_rotvec()))
        for r, rt in zip(R, R_true, strict=True)
    )
    focal = max(abs(c.K[0, 0] / t.K[0, 0] - 1) * 100 for c, t in zip(got, true, strict=True))
    pp = max(float(np.linalg.norm(c.K[:2, 2] - t.K[:2, 2])) for c, t in zip(got, true, strict=True))
    return mm, deg, focal, pp


def timed(fn, runs: int) -> list[float]:
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            fn()
        times.append(time.perf_counter() - t)
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--size", type=parse_size, default=(1280, 720))
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rig = Rig(irregular_rig(tuple(args.size)).cameras[:4])
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t = time.perf_counter()
        folder = write_board_folder(
            tmp / "frames", rig, BOARD, placements(rig, args.frames, np.random.default_rng(args.seed))
        )
        render_s = time.perf_counter() - t
        intr, calib, calib2 = tmp / "intrinsics.toml", tmp / "calibration.toml", tmp / "calibration2.toml"
        rows = [
            ("intrinsics", timed(lambda: run_intrinsics(folder, BOARD, intr), args.runs)),
            (
                "extrinsics --intrinsics",
                timed(lambda: run_extrinsics(folder, BOARD, calib, intrinsics=intr), args.runs),
            ),
            ("extrinsics", timed(lambda: run_extrinsics(folder, BOARD, calib2), args.runs)),
        ]
        true_intr = tmp / "true.toml"
        rig.save(true_intr)
        calib3 = tmp / "calibration3.toml"
        report = run_extrinsics(folder, BOARD, calib3, intrinsics=true_intr, say=lambda s: None)
        errors = [rig_errors(Rig.load(p), rig) for p in (calib3, calib2)]
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    print(f"machine: {platform.node()} {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")  # fmt: skip
    print(f"settings: {len(rig)} cameras {args.size[0]}x{args.size[1]}, {args.frames} frames each, {BOARD.describe()}, "
          f"{args.runs} runs; rendering (not timed) {render_s:.0f} s")  # fmt: skip
    print(f"board views per camera: {report['board_views']}; shared: {report['board_views_shared']}")
    print()
    print(f"| {'command':26s} | median s | min s | max s |")
    print(f"|{'-' * 28}|----------|-------|-------|")
    for name, times in rows:
        print(f"| {name:26s} | {statistics.median(times):8.1f} | {min(times):5.1f} | {max(times):5.1f} |")
    print()
    print(
        "| extrinsics with | centre error mm (max) | rotation error deg (max) | focal error % (max) | principal point error px (max) |"
    )
    print("|---|---|---|---|---|")
    for name, (mm, deg, focal, pp) in zip(
        ["the true intrinsics", "intrinsics fitted from these views"], errors, strict=True
    ):
        print(f"| {name} | {mm:.2f} | {deg:.3f} | {focal:.3f} | {pp:.1f} |")


if __name__ == "__main__":
    main()
