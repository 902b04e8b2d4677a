"""Benchmark: extremal contours of the default body in 6 cameras (640x480).

Prints the median time (over repeats) of points + per-cone Jacobian blocks, with and without
the sliding term and visibility, and of the explicit (M, 2, nv) Jacobian, for the compiled pass
(``backend="numba"``, the default) and the NumPy reference (``backend="numpy"``); the baseline
in the same run is Pinocchio's forward kinematics + 18 frame Jacobians (what any Jacobian
costs). Also the compiled pass's first-call time in a fresh process: cold (Numba's on-disk
cache emptied, so it compiles) and cached (loaded from that cache).

    python bench/bench_contours.py [--repeats 15] [--samples 20] [--no-compile-time]
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from tracker.body import Body
from tracker.camera.rig import Rig
from tracker.contours import extremal_contours

FIRST_CALL = """
import time
t0 = time.perf_counter()
import numpy as np
from tracker.body import Body
from tracker.camera import Rig
from tracker.contours import extremal_contours
body, rig = Body.from_urdf(), Rig.ring(6, (640, 480))
q = body.neutral()
t1 = time.perf_counter()
extremal_contours(body, q, rig, backend="numba")
t2 = time.perf_counter()
extremal_contours(body, q, rig, backend="numba")
t3 = time.perf_counter()
print(t2 - t1, t3 - t2)
"""


def median_ms(fn, repeats: int, inner: int = 10) -> float:
    times = []
    fn()
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - t0) / inner)
    return 1e3 * float(np.median(times))


def first_call_seconds(cache_dir: str) -> tuple[float, float]:
    """First and second call of the compiled pass in a fresh interpreter, seconds."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run(
        [sys.executable, "-c", FIRST_CALL], env=env, capture_output=True, text=True, check=True
    )
    first, second = (float(v) for v in out.stdout.split())
    return first, second


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--samples", type=int, default=20)
    parser.add_argument("--no-compile-time", action="store_true", help="skip the first-call measurement")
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
          f"python {platform.python_version()}, numpy {np.__version__}, load average "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())}")  # fmt: skip
    print(f"settings: 6 cameras 640x480, {len(body.cones)} cones, {S} samples/line, "
          f"{len(res)} points ({res.visible.sum()} visible), median of {args.repeats} x 10 calls")  # fmt: skip

    def cases(backend):
        def run(**kw):
            return lambda: extremal_contours(body, q(), rig, samples_per_line=S, backend=backend, **kw)

        return [
            ("points + blocks + visibility (sliding)", run()),
            ("points + blocks, no visibility (sliding)", run(visibility=False)),
            ("points + blocks + visibility, no sliding", run(sliding=False)),
            ("points + blocks, no visibility, no sliding", run(sliding=False, visibility=False)),
            ("... + explicit (M, 2, nv) Jacobian",
             lambda: extremal_contours(body, q(), rig, samples_per_line=S, backend=backend).jacobian),
        ]  # fmt: skip

    def baseline():
        return body.kinematics(q())

    compiled = cases("numba")
    reference = cases("numpy")
    print("ratios: medians over the repeats of per-repeat ratios; baseline, compiled and NumPy are "
          "measured in turn within each repeat, so that they see the same load")  # fmt: skip
    print(f"{'case':<44} {'numba ms':>9} {'x base':>7} {'numpy ms':>9} {'x base':>7} {'numpy/numba':>11}")
    bases = []
    for (name, fast), (_, ref) in zip(compiled, reference, strict=True):
        t = np.array([[median_ms(f, 1) for f in (baseline, fast, ref)] for _ in range(args.repeats)])
        bases.append(t[:, 0])
        a, b = np.median(t[:, 1]), np.median(t[:, 2])
        ra, rb, rab = (
            np.median(t[:, 1] / t[:, 0]),
            np.median(t[:, 2] / t[:, 0]),
            np.median(t[:, 2] / t[:, 1]),
        )
        print(f"{name:<44} {a:9.3f} {ra:7.1f} {b:9.3f} {rb:7.1f} {rab:11.1f}")
    print(
        f"{'baseline: Pinocchio FK + 18 cone Jacobians':<44} {np.median(np.concatenate(bases)):9.3f} {1.0:7.1f}"
    )
    print("target: points + Jacobian blocks + visibility <= 15x the baseline")
    if not args.no_compile_time:
        cache = tempfile.mkdtemp(prefix="numba_cache_")
        try:
            cold = first_call_seconds(cache)
            cached = first_call_seconds(cache)
        finally:
            shutil.rmtree(cache, ignore_errors=True)
        print(f"compiled pass, first call in a fresh process: cold (compiles) {cold[0]:.2f} s, "
              f"cached {cached[0]:.2f} s; second call {1e3 * cached[1]:.2f} ms")  # fmt: skip


if __name__ == "__main__":
    main()
