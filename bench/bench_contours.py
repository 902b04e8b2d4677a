"""Benchmark: extremal contours of the default body in 6 cameras (640x480).

Prints the median time (over repeats) of points + per-cone Jacobian blocks, with and without
the sliding term and visibility, and of the explicit (M, 2, nv) Jacobian; the baseline in the
same run is Pinocchio's forward kinematics + 18 frame Jacobians (what any Jacobian costs).

    python bench/bench_contours.py [--repeats 15] [--samples 20]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from tracker.body import Body
from tracker.camera import Rig
from tracker.contours import extremal_contours


def median_ms(fn, repeats: int, inner: int = 10) -> float:
    times = []
    fn()
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - t0) / inner)
    return 1e3 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--samples", type=int, default=20)
    args = parser.parse_args()
    body = Body.from_urdf()
    rig = Rig.ring(6, (640, 480))
    rng = np.random.default_rng(0)
    qs = [body.random_configuration(rng, 0.3) for _ in range(4)]
    S = args.samples
    state = {"i": 0}

    def q():
        state["i"] = (state["i"] + 1) % len(qs)
        return qs[state["i"]]

    res = extremal_contours(body, qs[0], rig, samples_per_line=S)
    print("# bench_contours")
    print(f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cpus, "
          f"python {platform.python_version()}, numpy {np.__version__}")  # fmt: skip
    print(f"settings: 6 cameras 640x480, {len(body.cones)} cones, {S} samples/line, "
          f"{len(res)} points ({res.visible.sum()} visible), median of {args.repeats} x 10 calls")  # fmt: skip
    rows = [
        ("baseline: Pinocchio FK + 18 cone Jacobians", lambda: body.kinematics(q())),
        ("points + blocks + visibility (sliding)", lambda: extremal_contours(body, q(), rig, samples_per_line=S)),
        ("points + blocks, no visibility (sliding)",
         lambda: extremal_contours(body, q(), rig, samples_per_line=S, visibility=False)),
        ("points + blocks + visibility, no sliding",
         lambda: extremal_contours(body, q(), rig, samples_per_line=S, sliding=False)),
        ("points + blocks, no visibility, no sliding",
         lambda: extremal_contours(body, q(), rig, samples_per_line=S, sliding=False, visibility=False)),
        ("... + explicit (M, 2, nv) Jacobian",
         lambda: extremal_contours(body, q(), rig, samples_per_line=S).jacobian),
    ]  # fmt: skip
    base = None
    print(f"{'case':<48} {'median ms':>10} {'x baseline':>11}")
    for name, fn in rows:
        ms = median_ms(fn, args.repeats)
        base = base or ms
        print(f"{name:<48} {ms:10.3f} {ms / base:11.1f}")
    print("target: <= 2 ms for points + Jacobian blocks + visibility")


if __name__ == "__main__":
    main()
