"""Benchmark: the solver's bounded step (active set) against casadi QP solvers.

Each LM step minimises the local model 1/2 dv^T A dv + g^T dv with every joint kept within its
limits (box constraints on 34 of the 40 unknowns). This compares our active-set solve
(FrameSolver.bounded_step) with casadi's qpOASES and OSQP on the same problems: real damped
normal equations of a synthetic walk frame, at configurations where some joints sit on (or
near) their limits. Reported: median time per step, and the model cost relative to the best
of the three (0 = optimal).

    python bench/bench_solver.py [--problems 30]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from tracker.body import Body
from tracker.evidence.builder import EvidenceBuilder
from tracker.fit.solver import FrameSolver
from tracker.io.qcsv import read_q_csv
from tracker.io.take import open_take
from tracker.synth.clip import shipped_clip, synthesise_take


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", type=int, default=30)
    args = parser.parse_args()
    take = Path(tempfile.mkdtemp()) / "take"
    synthesise_take(shipped_clip("walk"), take, cameras=6, size=(320, 240), frames=3, seed=0)
    body = Body.from_urdf(take / "truth_body.urdf")
    opened = open_take(take)
    rig, tf = opened.rig, opened.frames
    _, qt, _ = read_q_csv(take / "truth_q.csv")
    ev = EvidenceBuilder.from_take(tf, use_masks=False).take_frame(tf, 1)
    solver = FrameSolver(body, rig)
    rng = np.random.default_rng(0)
    nv = body.nv
    qp_solvers = {}
    for name in ("qpoases", "osqp"):
        H = ca.DM.ones(nv, nv).sparsity()
        try:
            qp_solvers[name] = ca.conic(
                "qp",
                name,
                {"h": H},
                {"printLevel": "none"}
                if name == "qpoases"
                else {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9}},
            )
        except RuntimeError as exc:
            print(f"{name}: not available ({exc})")
    times = {"active set": []} | {k: [] for k in qp_solvers}
    gaps = {k: [] for k in times}
    active = []
    for _ in range(args.problems):
        q = body.clip(qt[1] + np.r_[np.zeros(7), rng.normal(0, 0.3, nv - 6)])
        j = rng.choice(nv - 6, 8, replace=False)
        q[7 + j] = np.where(rng.random(8) < 0.5, body.lower[7 + j], body.upper[7 + j])  # on a bound
        state = solver.evaluate(q, [ev[n] for n in rig.names], q)
        Hm, g = solver.normal_equations(state)
        A = Hm + 1e-3 * np.diag(np.diag(Hm))
        lo = solver._lower_v - np.r_[np.zeros(6), q[7:]]
        hi = solver._upper_v - np.r_[np.zeros(6), q[7:]]
        sol = {}
        t0 = time.perf_counter()
        sol["active set"] = solver.bounded_step(A, g, q)
        times["active set"].append(time.perf_counter() - t0)
        for name, qps in qp_solvers.items():
            lbx = np.where(np.isfinite(lo), lo, -1e20)
            ubx = np.where(np.isfinite(hi), hi, 1e20)
            t0 = time.perf_counter()
            r = qps(h=ca.DM(A), g=ca.DM(g), lbx=ca.DM(lbx), ubx=ca.DM(ubx))
            times[name].append(time.perf_counter() - t0)
            sol[name] = np.asarray(r["x"]).ravel()
        cost = {k: 0.5 * v @ A @ v + g @ v for k, v in sol.items()}
        best = min(cost.values())
        for k, c in cost.items():
            gaps[k].append((c - best) / max(abs(best), 1e-12))
        d = sol["active set"]
        active.append(int(np.sum((np.abs(d[6:] - lo[6:]) < 1e-12) | (np.abs(d[6:] - hi[6:]) < 1e-12))))
    print("# bench_solver")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cpus, casadi {ca.__version__}")
    print(f"settings: {args.problems} damped normal-equation problems of a 6-camera walk frame (nv = {nv}), "
          f"8 joints forced onto a bound each, median {np.median(active):.0f} joints active at the solution")  # fmt: skip
    print(
        f"{'method':<12} {'median ms':>10} {'x active set':>13} {'median rel. cost gap':>21} {'max gap':>9}"
    )
    base = np.median(times["active set"])
    for k in times:
        print(f"{k:<12} {1e3 * np.median(times[k]):10.3f} {np.median(times[k]) / base:13.1f} "
              f"{np.median(gaps[k]):21.2e} {np.max(gaps[k]):9.2e}")  # fmt: skip


if __name__ == "__main__":
    main()
