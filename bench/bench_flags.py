"""Benchmark: flags a user can trust. On good tracks of bodies not ours few frames are flagged;
induced losses are flagged (or re-found) within 2 frames.

For every take (realistic meshes, ``tracker.synth.mesh_take``; our own renders of the shared
clips), tracked with the default options from the truth's first frame:

- the clean run: the share of frames flagged (a failure flag), and its flags;
- induced losses, each a run of its own: at frame f (10, 20, 30) the frame's start is wrong,
  one limb turned by 45 degrees at the shoulder or hip (``LIMBS``) or the legs swapped; or one
  view (the first camera) is blanked for 5 frames from f. A case is *found* when one of frames
  f .. f + 2 has a failure flag or a ``refound`` note (the lost-limb search re-placed a limb);
  a case is a *loss* when its MPJPE exceeds the clean run's by more than 20 mm in one of those
  frames (a wrong start the fit undoes by itself is no loss; on a body not ours the clean run
  itself can be above 30 mm, so the loss is what the perturbation added). The table gives
  found / cases and found / losses per kind; the losses not found are listed after it.

    python bench/bench_flags.py [--meshes walk_female_shirt ...] [--clips walk punch ...]
                                [--keep DIR] [--frames 40]
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import tempfile
import warnings
from pathlib import Path

import cv2
import numpy as np

import tracker.pipeline.frame_loop as frame_loop
from tracker.body import Body
from tracker.io.results import FAILURE_FLAGS, read_results
from tracker.io.trc import read_trc
from tracker.pipeline.evaluation import evaluate_run
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import track_take
from tracker.track.tracker import Tracker

#: (name, joint, degrees) of the limb perturbations: the joint's angle moved at the frame's start
LIMBS = (("right arm", "shoulder_r_flexion", 45.0), ("left arm", "shoulder_l_abduction", 45.0),
         ("right leg", "hip_r_flexion", 45.0), ("left leg", "hip_l_abduction", -45.0))  # fmt: skip
AT_FRAMES = (10, 20, 30)
LOST_MM = 20.0  # the MPJPE a loss adds to the clean run's, mm


def _perturbing(at: int, change):
    """A Tracker class whose prediction for frame ``at`` is ``change(body, q)``."""

    class Perturbed(Tracker):
        def step(self, frame, evidence_fn):
            if frame == at:
                self._last = self.body.clip(change(self.body, self._last.copy()))
                self._velocity = None
            return super().step(frame, evidence_fn)

    return Perturbed


def _q_index(body, joint: str) -> int:
    return body.model.joints[body.model.getJointId(joint)].idx_q


def _turn(joint: str, degrees: float):
    def change(body, q):
        q[_q_index(body, joint)] += np.radians(degrees)
        return q

    return change


def _swap_legs(body, q):
    names = body.joint_names
    for n in names:
        if "_r_" in n and n.replace("_r_", "_l_") in names and n.split("_")[0] in ("hip", "knee", "ankle"):
            i, j = _q_index(body, n), _q_index(body, n.replace("_r_", "_l_"))
            q[i], q[j] = q[j], q[i]
    return q


def _blank_view(take: Path, copy: Path, at: int) -> Path:
    shutil.copytree(take, copy, dirs_exist_ok=True)
    cam = sorted(p.name for p in (copy / "images").iterdir())[0]
    for f in range(at, at + 5):
        path = copy / "images" / cam / f"{f:06d}.png"
        if path.is_file():
            cv2.imwrite(str(path), np.zeros_like(cv2.imread(str(path))))
        mask = copy / "masks" / cam / f"{f:06d}.png"
        if mask.is_file():
            cv2.imwrite(str(mask), np.zeros_like(cv2.imread(str(mask), cv2.IMREAD_GRAYSCALE)))
    return copy


def _run(take: Path, out: Path, frames: int | None, tracker_class=Tracker, body: Path | None = None):
    """A default run; with ``body`` (the clean run's body.urdf) that body as it is (scaled and
    calibrated already: the induced cases do not calibrate again)."""
    saved = frame_loop.Tracker
    frame_loop.Tracker = tracker_class
    kw = {"body": Body.from_urdf(body), "options": RunOptions(calibrate="off", scale=False)} if body else {}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            summary = track_take(take, out, init_trc=take / "truth.trc", frames=frames, force=True, **kw)
    finally:
        frame_loop.Tracker = saved
    res = read_results(out)
    ev = evaluate_run(res, read_trc(take / "truth.trc"))
    flags = [set(filter(None, str(r.get("flags", "")).split("|"))) for r in res.diagnostics]
    return summary, ev.per_frame_mm, flags


def _found(flags, at: int) -> bool:
    window = flags[at : at + 3]
    return any(f & set(FAILURE_FLAGS) or any(x.startswith("refound:") for x in f) for f in window)


def _case(label: str, flags, err, clean, at: int) -> tuple:
    """(found, loss, label, the MPJPE added to the clean run's (max over f .. f + 2, mm), the
    window's flags)."""
    added = float(np.nanmax(np.asarray(err[at : at + 3]) - np.asarray(clean[at : at + 3])))
    seen = "|".join(sorted(set().union(*flags[at : at + 3]))) if flags[at : at + 3] else ""
    return _found(flags, at), added > LOST_MM, label, added, seen


def bench_take(take: Path, work: Path, frames: int) -> dict:
    clean = work / f"clean_{take.name}"
    summary, per_frame, _ = _run(take, clean, frames)
    body = clean / "body.urdf"
    row = {"take": take.name, "frames": summary["frames"], "flagged": summary["flagged_frames"],
           "flag_counts": {k: v for k, v in summary["flag_counts"].items() if k in FAILURE_FLAGS},
           "mismatch": "model_mismatch" in summary, "mpjpe": float(np.nanmean(per_frame))}  # fmt: skip
    cases = {"limb": [], "legs swapped": [], "view blanked": []}
    for at in AT_FRAMES:
        if at + 3 > summary["frames"]:
            continue
        for name, joint, deg in LIMBS:
            _, err, flags = _run(take, work / "case", at + 3, _perturbing(at, _turn(joint, deg)), body)
            cases["limb"].append(_case(f"{name} at {at}", flags, err, per_frame, at))
        _, err, flags = _run(take, work / "case", at + 3, _perturbing(at, _swap_legs), body)
        cases["legs swapped"].append(_case(f"legs swapped at {at}", flags, err, per_frame, at))
        blank = _blank_view(take, work / "blank_take", at)
        _, err, flags = _run(blank, work / "case", at + 5, body=body)
        cases["view blanked"].append((_found(flags, at), True, f"view blanked at {at}", 0.0, ""))
        shutil.rmtree(blank)
    row["cases"] = cases
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", nargs="*", default=["walk_female_shirt", "kick_tall_thin"])
    ap.add_argument("--clips", nargs="*", default=["walk", "punch"])
    ap.add_argument("--takes", nargs="*", default=[], help="take folders already made (with truth.trc)")
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--keep", default=None, help="folder for the takes and runs")
    args = ap.parse_args()
    print(
        f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    )
    print(f"settings: 6 cameras 640x480 ring, --init from the truth, default options, frames {args.frames}; "
          f"induced at frames {AT_FRAMES}")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.keep or tmp)
        work.mkdir(parents=True, exist_ok=True)
        takes = [Path(t) for t in args.takes]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for mesh in args.meshes:
                from tracker.synth.mesh_take import synthesise_mesh_take

                take = work / f"take_mesh_{Path(mesh).stem}"
                if not (take / "take.json").is_file():
                    synthesise_mesh_take(mesh, take, size=(640, 480), frames=args.frames, progress=False)
                takes.append(take)
            for clip in args.clips:
                from bench_tracking import clip_motion

                from tracker.synth.clip import synthesise_take

                take = work / f"take_clip_{clip}"
                if not (take / "take.json").is_file():
                    synthesise_take(clip_motion(clip), take, cameras=6, size=(640, 480), frames=args.frames)
                takes.append(take)
        rows = []
        for take in takes:
            row = bench_take(take, work, args.frames)
            rows.append(row)
            print(row["take"], row["flagged"], "/", row["frames"], row["flag_counts"], flush=True)
    print()
    print(
        "| take | MPJPE | flagged (clean run) | its flags | whole-take mismatch | limb turned 45°: found / cases (losses found / losses) | legs swapped | view blanked 5 frames |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        cells = []
        for kind in ("limb", "legs swapped", "view blanked"):
            c = r["cases"][kind]
            found, lost = sum(x[0] for x in c), [x[0] for x in c if x[1]]
            cells.append(
                f"{found} / {len(c)} ({sum(lost)} / {len(lost)})"
                if kind != "view blanked"
                else f"{found} / {len(c)}"
            )
        counts = ", ".join(f"{k} {v}" for k, v in r["flag_counts"].items()) or "-"
        print(f"| {r['take']} | {r['mpjpe']:.1f} mm | {r['flagged']} / {r['frames']} ({100 * r['flagged'] / max(r['frames'], 1):.0f}%) "
              f"| {counts} | {'yes' if r['mismatch'] else 'no'} | " + " | ".join(cells) + " |")  # fmt: skip
    print(
        f"\nfound: a failure flag or a refound note within 2 frames of the induced loss; loss: the MPJPE "
        f"{LOST_MM:.0f} mm above the clean run's there."
    )
    print("\nlosses not found (take, case, MPJPE added mm, the window's flags):")
    for r in rows:
        for kind in ("limb", "legs swapped"):
            for found, loss, label, added, seen in r["cases"][kind]:
                if loss and not found:
                    print(f"  {r['take']}: {label}, +{added:.0f} mm, flags: {seen or '-'}")


if __name__ == "__main__":
    main()
