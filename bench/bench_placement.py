"""Benchmark: where the tracked joints sit in the person's flesh, per keypoint, on mesh bodies.

The silhouettes place our cones on the person's flesh; the joints then sit wherever the body
model puts them inside its cones. This bench measures, on skinned mesh bodies with their own
skeleton's joints as truth (``tracker.synth.mesh_take``), each keypoint's mean offset from the
truth in a body frame that carries it (``PARENT_JOINT``: the pelvis for the hips, the thigh for
the knee, the shank for the ankle and toe, the torso for the neck and shoulders, the arm's
segments for elbow and wrist): ``R_parent^T (x_true - x_tracked)``, mm, x forward, y left, z up
at the neutral pose. A constant offset there is a placement of the cones about the joints (or a
keypoint definition) that differs from the person's; the default body's placements
(``model/humanoid.urdf``: the pelvis cone ahead of the hip joints, the shank cone's tilt, the
foot cone's side and the big toe) are set from these offsets on training bodies that are not
the benchmark's (docs/results.md, "Where the joints sit in the flesh").

Each mesh is rendered into the 6-camera 640x480 ring and tracked with the default options from
the truth's first frame (``--init``), as ``bench/bench_mesh.py`` does. ``--urdf FILE`` tracks
with another default body (an older ``model/humanoid.urdf``, for example from ``git show``) in
the same run, for the comparison. ``--clips walk run ...`` adds our own renders of the shared
clips (``tracker.synth.clip``, rendered with the default body that tracks them: the placements
must cost the matched body nothing).

    python bench/bench_placement.py --meshes A.npz B.npz ... [--clips walk ...] [--urdf OLD.urdf] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin

import tracker.body.body as body_module
from tracker.body import Body
from tracker.io.results import read_results
from tracker.io.trc import read_trc
from tracker.pipeline.evaluation import evaluate_run
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import track_take
from tracker.synth.clip import synthesise_take
from tracker.synth.mesh_take import synthesise_mesh_take

#: keypoint -> the joint whose frame its offset is measured in
PARENT_JOINT = {
    "Hip": "root_joint", "RHip": "root_joint", "LHip": "root_joint",
    "RKnee": "hip_r_rotation", "LKnee": "hip_l_rotation",
    "RAnkle": "knee_r_rotation", "LAnkle": "knee_l_rotation",
    "RBigToe": "knee_r_rotation", "LBigToe": "knee_l_rotation",
    "Neck": "torso_rotation", "Head": "head_lateral",
    "RShoulder": "torso_rotation", "LShoulder": "torso_rotation",
    "RElbow": "shoulder_r_rotation", "LElbow": "shoulder_l_rotation",
    "RWrist": "elbow_r_pronation", "LWrist": "elbow_l_pronation",
}  # fmt: skip
#: the keypoints the table shows (the placements the default body sets, and the shoulders)
SHOWN = ("Hip", "RAnkle", "LAnkle", "RBigToe", "LBigToe", "RShoulder", "LShoulder")


def keypoint_offsets_mm(out: Path, truth) -> dict[str, np.ndarray]:
    """Each keypoint's mean offset (3,), mm, truth minus tracked, in its ``PARENT_JOINT``'s
    frame, over the frames of the result folder ``out``."""
    results = read_results(out)
    body = Body.from_urdf(out / "body.urdf")
    names = [n for n in results.keypoint_names if n in truth.names and n in PARENT_JOINT]
    est = results.keypoints[:, [results.keypoint_names.index(n) for n in names]]
    ref = truth.points[results.frames][:, [truth.names.index(n) for n in names]]
    joints = [body.model.getJointId(PARENT_JOINT[n]) for n in names]
    local = np.full((len(results.q), len(names), 3), np.nan)
    for f, q in enumerate(results.q):
        pin.forwardKinematics(body.model, body.data, q)
        for k, j in enumerate(joints):
            local[f, k] = body.data.oMi[j].rotation.T @ (ref[f, k] - est[f, k])
    return {n: np.nanmean(local[:, k], axis=0) * 1e3 for k, n in enumerate(names)}


def run_mesh(mesh: Path, work: Path, label: str) -> dict:
    """Render ``mesh`` (once per work folder), track it with the current default body; its
    MPJPE, offset-free MPJPE, lost frames and keypoint offsets."""
    take = work / f"take_{mesh.stem}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if not (take / "truth.trc").is_file():
            synthesise_mesh_take(mesh, take, size=(640, 480), progress=False)
        out = work / f"out_{mesh.stem}_{label}"
        track_take(take, out, init_trc=take / "truth.trc", options=RunOptions(), force=True)
    truth = read_trc(take / "truth.trc")
    ev = evaluate_run(read_results(out), truth, body=Body.from_urdf(out / "body.urdf"))
    return {"mesh": mesh.stem, "body": label, "mpjpe": ev.mpjpe_mm, "free": ev.offset_free_mpjpe_mm,
            "lost": ev.lost_frames, "frames": ev.frames, "per_joint": ev.per_joint_mm,
            "offsets": keypoint_offsets_mm(out, truth)}  # fmt: skip


def run_clip(clip: str, work: Path, label: str) -> dict:
    """Render the shared clip ``clip`` with the current default body (6 x 640x480) and track it
    with the same body from the truth's first frame: its MPJPE."""
    from bench_tracking import clip_path

    take = work / f"take_{clip}_{label}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if not (take / "take.json").is_file():
            synthesise_take(clip_path(clip), take, cameras=6, size=(640, 480))
        out = work / f"out_{clip}_{label}"
        track_take(take, out, init_trc=take / "truth.trc", options=RunOptions(), force=True)
    ev = evaluate_run(read_results(out), read_trc(take / "truth.trc"))
    return {"clip": clip, "body": label, "mpjpe": ev.mpjpe_mm, "lost": ev.lost_frames, "frames": ev.frames}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", nargs="+", type=Path, default=[], help="mesh motions (.npz)")
    ap.add_argument("--clips", nargs="+", default=[], help="shared clips rendered with our body (walk run ...)")
    ap.add_argument("--urdf", type=Path, help="also track with this file as the default body")
    ap.add_argument("--keep", type=Path, help="folder to keep the takes and results in")
    args = ap.parse_args()
    print(f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}")  # fmt: skip
    print("settings: ring of 6 cameras 640x480, background subtraction, --init from the truth, defaults")
    shipped = body_module.default_urdf_path
    bodies = {"shipped": shipped}
    if args.urdf:
        bodies[args.urdf.name] = lambda: args.urdf.resolve()
    rows, clips = [], []
    with tempfile.TemporaryDirectory() as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        try:
            for label, path in bodies.items():
                body_module.default_urdf_path = path  # Body.from_urdf() without a path reads it
                rows += [run_mesh(m, work, label.replace(".", "_")) for m in args.meshes]
                clips += [run_clip(c, work, label.replace(".", "_")) for c in args.clips]
        finally:
            body_module.default_urdf_path = shipped
    print()
    print("| mesh | default body | frames | MPJPE mm | offset-free mm | lost (> 30 mm) | "
          + " | ".join(f"{n} offset mm (x, y, z)" for n in SHOWN) + " |")  # fmt: skip
    print("|---|---|---|---|---|---|" + "---|" * len(SHOWN))
    for r in rows:
        offsets = " | ".join(
            "{:+.0f}, {:+.0f}, {:+.0f}".format(*r["offsets"][n]) if n in r["offsets"] else "-" for n in SHOWN
        )
        print(f"| {r['mesh']} | {r['body']} | {r['frames']} | {r['mpjpe']:.1f} | {r['free']:.1f} | "
              f"{r['lost']} | {offsets} |")  # fmt: skip
    for label in dict.fromkeys(r["body"] for r in rows):
        mine = [r for r in rows if r["body"] == label]
        mean = {n: np.mean([r["offsets"][n] for r in mine if n in r["offsets"]], axis=0) for n in SHOWN}
        print(f"| mean of {len(mine)} | {label} | | {np.mean([r['mpjpe'] for r in mine]):.1f} | "
              f"{np.mean([r['free'] for r in mine]):.1f} | | "
              + " | ".join("{:+.0f}, {:+.0f}, {:+.0f}".format(*mean[n]) for n in SHOWN) + " |")  # fmt: skip
    if clips:
        labels = list(dict.fromkeys(r["body"] for r in clips))
        print("\nOur own renders (rendered and tracked with the same default body), MPJPE mm / lost frames:\n")
        print("| clip | " + " | ".join(labels) + " |")
        print("|---|" + "---|" * len(labels))
        for clip in args.clips:
            cells = [next(r for r in clips if r["clip"] == clip and r["body"] == b) for b in labels]
            print(f"| {clip} | " + " | ".join(f"{r['mpjpe']:.2f} / {r['lost']}" for r in cells) + " |")
    print("\noffset: truth minus tracked, mean over frames, in the frame of the segment that carries "
          "the keypoint (x forward, y left, z up at the neutral pose).")  # fmt: skip


if __name__ == "__main__":
    main()
