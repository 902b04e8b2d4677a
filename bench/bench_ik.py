"""Benchmark of tracker.ik: speed per frame (cold and warm starts) and residuals per clip.

1. Random in-limits poses of the default body (any heading), keypoints from the model itself:
   the cold start (pelvis placement, trunk seeds, grid over each limb group) against the
   baseline measured in the same run, a plain LM from the pelvis placement with neutral
   joints. Success: rms < 1e-6 m (regularization 0, an exact fit exists).
2. The shared motion clips (../shared/data/motions, else the shipped walk and kick): the body
   scaled to the clip (``fit_subject``), then per frame a warm start from the previous frame
   and, separately, a cold start. Residual: the mean keypoint distance of a frame.

Run: ``python bench/bench_ik.py [--poses 50] [--seed 0]``
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from tracker.body import Body
from tracker.ik import fit_keypoints, fit_sequence, fit_subject, initial_configuration
from tracker.io.trc import read_trc

ROOT = Path(__file__).resolve().parents[1]
CLIPS = ["walk", "run", "kick", "punch", "dance_a"]


def clip_paths() -> list[Path]:
    shared = ROOT.parent / "shared" / "data" / "motions"
    paths = [shared / f"{c}.trc" for c in CLIPS if (shared / f"{c}.trc").exists()]
    return paths or sorted((ROOT / "tracker" / "data").glob("*.trc"))


def random_poses(body: Body, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        q = body.random_configuration(rng)
        R = pin.exp3(np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)])) @ pin.Quaternion(q[3:7]).matrix()
        q[3:7] = pin.Quaternion(R).coeffs()
        out.append(q)
    return out


def timed(f, *args, **kwargs):
    """(f(*args, **kwargs), seconds)."""
    t = time.perf_counter()
    r = f(*args, **kwargs)
    return r, time.perf_counter() - t


def baseline(body: Body, targets: dict):
    """A plain LM from the pelvis placement with neutral joints."""
    return fit_keypoints(body, targets, initial_configuration(body, targets), regularization=0.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=50, help="random poses for the cold-start comparison")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, "
          f"Python {platform.python_version()}, Pinocchio {pin.__version__}, NumPy {np.__version__}")  # fmt: skip
    body = Body.from_urdf()

    print(f"\n1. cold start on {args.poses} random model poses (seed {args.seed}), regularization 0")
    print(f"{'method':34s} {'success':>8s} {'median rms':>11s} {'median ms':>10s} {'max ms':>7s}")
    poses = random_poses(body, args.poses, np.random.default_rng(args.seed))
    targets = [dict(zip(body.keypoint_names, body.keypoints(q), strict=True)) for q in poses]
    methods = {
        "baseline: LM from pelvis placement": (baseline, {}),
        "cold start (seeds + limb grids)": (fit_keypoints, {"regularization": 0.0}),
    }
    for name, (f, kw) in methods.items():
        runs = [timed(f, body, t, **kw) for t in targets]
        rms = np.array([r.rms for r, _ in runs])
        ms = np.array([dt for _, dt in runs]) * 1e3
        print(f"{name:34s} {np.mean(rms < 1e-6) * 100:7.0f}% {np.median(rms):11.1e} "
              f"{np.median(ms):10.1f} {ms.max():7.1f}")  # fmt: skip

    print("\n2. shared clips, body scaled to each clip (default settings)")
    print(f"{'clip':8s} {'frames':>6s} {'scale s':>8s} {'warm ms':>8s} {'it':>4s} {'cold ms':>8s} "
          f"{'mean mm':>8s} {'max mm':>7s} {'cold max':>8s}  worst keypoint (mean mm)")  # fmt: skip
    for path in clip_paths():
        trc = read_trc(path)
        scaled, t_scale = timed(fit_subject, body, trc)
        _, qs, results = fit_sequence(scaled, trc, scale=False)
        warm, it = [], []
        for i in range(1, trc.n_frames):
            r, dt = timed(fit_keypoints, scaled, trc.frame(i), qs[i - 1], warn=False)
            warm.append(dt)
            it.append(r.iterations)
        cold = [timed(fit_keypoints, scaled, trc.frame(i), warn=False) for i in range(trc.n_frames)]
        means = np.array([r.mean for r in results])
        per_keypoint = {k: np.mean([r.residuals[k] for r in results]) for k in results[0].residuals}
        worst = max(per_keypoint, key=per_keypoint.get)
        print(f"{path.stem:8s} {trc.n_frames:6d} {t_scale:8.2f} {np.median(warm) * 1e3:8.2f} {np.median(it):4.0f} "
              f"{np.median([dt for _, dt in cold]) * 1e3:8.1f} {means.mean() * 1e3:8.2f} {means.max() * 1e3:7.2f} "
              f"{max(r.mean for r, _ in cold) * 1e3:8.2f}  {worst} {per_keypoint[worst] * 1e3:.1f}")  # fmt: skip


if __name__ == "__main__":
    main()
