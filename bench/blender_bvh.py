"""Blender's own BVH importer on our export: its bones against the body's keypoints.

What it shows: ``tracker export --format bvh`` (T-pose rest, hands and feet, centimetres,
Y-up) imported by Blender's importer (``bpy.ops.import_anim.bvh``, scale 0.01) puts every
bone head and tail on the body's keypoints (joints and End Sites) at every frame. Needs Blender
as a Python module (``pip install bpy``, not in CI: several hundred MB)::

    python bench/blender_bvh.py [--frames 5]
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tracker.body import Body  # noqa: E402
from tracker.io.bvh import write_bvh  # noqa: E402

#: keypoint -> (bone, "head" or "tail")
KEYPOINT_BONES = {
    "Hip": ("pelvis", "head"), "Neck": ("head", "head"), "Head": ("head", "tail"),
    **{f"{S}{k}": (f"{part}_{s}", end) for S, s in (("L", "l"), ("R", "r")) for k, part, end in (
        ("Hip", "thigh", "head"), ("Knee", "shank", "head"), ("Ankle", "foot", "head"),
        ("BigToe", "foot", "tail"), ("Shoulder", "upper_arm", "head"), ("Elbow", "forearm", "head"),
        ("Wrist", "hand", "head"))},
}  # fmt: skip


def run(frames: int) -> dict:
    """Export a random seeded motion, import it in Blender, compare bones with the keypoints."""
    import bpy

    body = Body.from_urdf(None)
    rng = np.random.default_rng(0)
    qs = np.stack([body.random_configuration(rng, spread=0.6) for _ in range(frames)])
    path = Path(tempfile.mkdtemp()) / "motion.bvh"
    write_bvh(path, body, qs, rate=30.0)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_anim.bvh(filepath=str(path), global_scale=0.01, frame_start=1, use_fps_scale=False)
    arm = bpy.context.selected_objects[0]
    # Blender's importer turns the Y-up file to its Z-up world: (X, Y, Z)_file -> (X, -Z, Y)
    file_from_blender = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    yup = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    worst, scene = 0.0, bpy.context.scene
    for f, q in enumerate(qs):
        scene.frame_set(f + 1)
        kp = body.keypoints(q)
        for k, name in enumerate(body.keypoint_names):
            bone, end = KEYPOINT_BONES[name]
            pb = arm.pose.bones[bone]
            local = np.array(pb.head if end == "head" else pb.tail)
            world_blender = np.array(arm.matrix_world @ type(pb.head)(local))
            ours = yup.T @ (file_from_blender @ world_blender)
            worst = max(worst, float(np.linalg.norm(ours - kp[k])))
    return {"blender": bpy.app.version_string, "frames": frames, "worst_keypoint_um": worst * 1e6}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=5)
    args = p.parse_args()
    figures = run(args.frames)
    print(f"machine: {platform.node()} {platform.machine()} python {platform.python_version()}")
    print(f"settings: shipped body, {args.frames} random frames (seed 0), cm, Y-up, T-pose rest")
    for k, v in figures.items():
        print(f"{k:24s} {v:.3f}" if isinstance(v, float) else f"{k:24s} {v}")


if __name__ == "__main__":
    main()
