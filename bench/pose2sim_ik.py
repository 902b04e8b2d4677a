"""Pose2Sim's OpenSim scaling and inverse kinematics on our exported Y-up TRC.

What it shows: a marker file written by ``tracker export --format trc`` (Y-up, Pose2Sim's axes,
Head at the top of the head) goes through Pose2Sim's own ``perform_scaling`` and ``perform_IK``
(its ``Model_Pose2Sim_simple.osim`` and Halpe26 marker set) and gives back the pelvis we
tracked: its position against our root (the midpoint of the hip joint centres) and its tilt,
list and rotation against our .mot's.

The motion is the shipped walk clip retargeted onto the body by our IK (the body's keypoints
are then exact, so the differences are Pose2Sim's model against ours). Needs the extra
``opensim`` and Pose2Sim (``pip install pose2sim``; Pose2Sim.kinematics with its imports is
enough)::

    python bench/pose2sim_ik.py [--frames 60] [--out /tmp/p2s_run]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tracker.body import Body  # noqa: E402
from tracker.io.axes import to_y_up  # noqa: E402
from tracker.io.markers import export_markers  # noqa: E402
from tracker.io.mot import mot_columns, read_mot  # noqa: E402
from tracker.io.qcsv import q_names  # noqa: E402
from tracker.io.trc import write_trc  # noqa: E402


def run(frames: int, out: Path, up: str = "y") -> dict:
    """Fit the walk clip, export the TRC (``up``: "y", or "z" to see what a Z-up file gives),
    run Pose2Sim's scaling and IK; the pelvis figures."""
    import logging

    from Pose2Sim import kinematics

    from tracker.ik import fit_sequence
    from tracker.io.trc import read_trc
    from tracker.synth.clip import shipped_clip

    logging.basicConfig(level=logging.WARNING)
    out.mkdir(parents=True, exist_ok=True)
    clip = read_trc(shipped_clip("walk"))
    body, qs, _ = fit_sequence(Body.from_urdf(None), clip, frames=slice(0, frames))
    rate = clip.rate
    names, points = export_markers(body, qs)
    trc = out / "walk_yup.trc"
    write_trc(trc, names, points, rate, up=up)
    setup = kinematics.get_opensim_setup_dir()
    t0 = time.perf_counter()
    kinematics.perform_scaling(trc, "HALPE_26", out, setup, use_simple_model=True,
                               subject_height=body.height(), subject_mass=70)  # fmt: skip
    kinematics.perform_IK(trc, out, setup, "HALPE_26")
    seconds = time.perf_counter() - t0
    ik = read_mot(out / "walk_yup.mot")
    ours_names, ours = mot_columns(q_names(body.joint_names), qs)
    col = {n: i for i, n in enumerate(ik.columns)}
    mine = {n: i for i, n in enumerate(ours_names)}
    pelvis = np.stack([ik.values[:, col[f"pelvis_t{a}"]] for a in "xyz"], axis=1)
    root = to_y_up(qs[:, :3])
    d = np.linalg.norm(pelvis - root, axis=1)
    hips = _hip_centres(out / "walk_yup.osim", ik)
    dh = np.linalg.norm(hips - root, axis=1)
    figures = {
        "frames": len(qs),
        "seconds": seconds,
        "pelvis_height_m": float(np.median(pelvis[:, 1])),
        "root_height_m": float(np.median(root[:, 1])),
        "pelvis_vs_root_m_median": float(np.median(d)),
        "pelvis_vs_root_m_max": float(d.max()),
        "hip_centres_vs_root_m_median": float(np.median(dh)),
        "hip_centres_vs_root_m_max": float(dh.max()),
    }
    for a in ("tilt", "list", "rotation"):
        diff = ik.values[:, col[f"pelvis_{a}"]] - ours[:, mine[f"pelvis_{a}"]]
        diff = (diff + 180) % 360 - 180
        figures[f"pelvis_{a}_deg"] = float(np.median(ik.values[:, col[f"pelvis_{a}"]]))
        figures[f"{a}_diff_deg_median"] = float(np.median(diff))
        figures[f"{a}_diff_deg_max_abs"] = float(np.abs(diff).max())
    return figures


def _hip_centres(model_path: Path, ik) -> np.ndarray:
    """(F, 3) midpoint of the hip joint centres of Pose2Sim's scaled model at its IK solution,
    Y-up ground: what our root is (the OpenSim pelvis origin sits above and behind it)."""
    import opensim

    model = opensim.Model(str(model_path))
    state = model.initSystem()
    coords = model.getCoordinateSet()
    out = np.empty((len(ik.times), 3))
    for f, row in enumerate(ik.values):
        for name, v in zip(ik.columns, row, strict=True):
            if coords.contains(name):
                c = coords.get(name)
                c.setValue(state, np.radians(v) if c.getMotionType() == 1 else v, False)
        model.realizePosition(state)
        out[f] = (
            sum(
                model.getJointSet().get(j).getParentFrame().getPositionInGround(state).to_numpy()
                for j in ("hip_r", "hip_l")
            )
            / 2
        )
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=60, help="frames of the walk clip")
    p.add_argument("--out", type=Path, default=Path("/tmp/pose2sim_ik"), help="work folder")
    p.add_argument("--up", choices=["y", "z"], default="y", help="axes of the TRC given to Pose2Sim")
    args = p.parse_args()
    figures = run(args.frames, args.out, args.up)
    print(f"machine: {platform.node()} {platform.machine()} python {platform.python_version()}")
    print(
        f"settings: walk clip, {figures['frames']} frames, {args.up}-up TRC, Pose2Sim HALPE_26, simple model"
    )
    print(f"{'figure':32s} value")
    for k, v in figures.items():
        print(f"{k:32s} {v:.4f}" if isinstance(v, float) else f"{k:32s} {v}")


if __name__ == "__main__":
    main()
