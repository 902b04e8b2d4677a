"""Real video end to end: the Pose2Sim demo take from its videos and calibration alone.

What it measures (no ground truth exists for this take):
- the tracker from videos + calibration only (automatic start, segmenter silhouettes), with the
  keypoint term (default), without it (chamfer only) and alone (keypoints only);
- per frame, an independent reference: every view's people detected on the whole image and the
  subject triangulated robustly (``tracker.camera.triangulation``), followed from frame to frame by
  proximity: the "keypoints alone" pipeline a Pose2Sim user runs. Its chosen detections are the
  views "where the detector is on him";
- on him: the model's pelvis within 0.25 m of the reference's (fraction of frames);
- the median distance, in pixels of the original 1088x1920 images, between the detector's
  keypoints in those views and (a) the model's keypoints projected, (b) the triangulated ones;
- the median silhouette disagreement (frames.csv), flagged frames, fps end to end.

Data: ``python -m pip download --no-deps pose2sim==0.10.49`` gives the wheel; pass it with
``--wheel`` (or the extracted ``Demo_MultiPerson`` folder with ``--take``).

    python bench/bench_real_video.py --wheel pose2sim-0.10.49-py3-none-any.whl [--frames 100]
"""

from __future__ import annotations

import argparse
import json
import pickle
import platform
import sys
import tempfile
import time
import warnings
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from tracker.body import Body
from tracker.body.keypoint_names import DETECTOR_NAMES
from tracker.camera.rig import Rig
from tracker.camera.triangulation import Candidate, triangulate_person
from tracker.errors import TrackingError
from tracker.evidence.evidence import EvidenceOptions
from tracker.evidence.segmenter import MediaPipeSegmenter
from tracker.fit.solver import SolverOptions
from tracker.io.qcsv import read_q_csv
from tracker.io.take import open_take
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import track_take
from tracker.track.tracker import TrackerOptions

DEMO = "Pose2Sim/Demo_MultiPerson"


def demo_take(args) -> Path:
    if args.take:
        return Path(args.take)
    wheel = Path(args.wheel) if args.wheel else next(Path.cwd().glob("pose2sim-*.whl"), None)
    if wheel is None or not wheel.is_file():
        sys.exit("no data: python -m pip download --no-deps pose2sim==0.10.49, then --wheel <the .whl>")
    out = Path(tempfile.gettempdir()) / "tracker_pose2sim_demo"
    if not (out / DEMO / "videos").is_dir():
        with zipfile.ZipFile(wheel) as z:
            z.extractall(out, [n for n in z.namelist() if n.startswith(DEMO + "/")])
    return out / DEMO


def detections(take: Path, rig: Rig, frames: int) -> list[dict[str, list[Candidate]]]:
    """Per frame and camera, the people detected on the whole image (up to 3)."""
    seg = MediaPipeSegmenter()
    src = open_take(take).frames
    try:
        return [
            {
                n: [Candidate(p.keypoints, p.confidence) for p in seg.detect_people(src.read(i)[n], 3)]
                for n in rig.names
            }
            for i in range(frames)
        ]
    finally:
        seg.close()
        src.close()


def cached_detections(take: Path, rig: Rig, frames: int, out: Path) -> list[dict[str, list[Candidate]]]:
    """``detections``, kept in ``out/detections_<frames>.pkl`` (they depend only on the take
    and the detector, and take minutes)."""
    out.mkdir(parents=True, exist_ok=True)
    cache = out / f"detections_{frames}.pkl"
    if cache.is_file():
        return pickle.loads(cache.read_bytes())
    found = detections(take, rig, frames)
    cache.write_bytes(pickle.dumps(found))
    return found


def reference(rig: Rig, per_frame: list[dict[str, list[Candidate]]], near: np.ndarray | None = None):
    """Per frame: the subject triangulated robustly from the whole-image detections, followed
    through the take as Pose2Sim's tracking does (frame 0: the person nearest where the cameras
    aim, or nearest ``near``; then the person nearest the previous frame's pelvis), and the
    detections it used."""
    out = []
    hips = [DETECTOR_NAMES.index("RHip"), DETECTOR_NAMES.index("LHip")]
    for cands in per_frame:
        try:
            person = triangulate_person(rig, cands, near=near)
        except TrackingError:
            out.append(None)
            continue
        hip = person.points[hips].mean(0)
        if np.isfinite(hip).all():
            near = hip
        views = {
            n: cands[n][c].swapped() if swapped else cands[n][c] for n, (c, swapped) in person.views.items()
        }
        out.append((person, views))
    return out


def keypoint_distances(rig: Rig, body: Body, qs: np.ndarray, ref) -> dict:
    """Median pixel distances to the reference's detections: model vs triangulated."""
    names = [n for n in DETECTOR_NAMES if n in body.keypoint_names]
    det_idx = [DETECTOR_NAMES.index(n) for n in names]
    body_idx = [body.keypoint_names.index(n) for n in names]
    model_d, joint_d, tri_d, on_him = [], [], [], []
    for f, r in enumerate(ref):
        if r is None or f >= len(qs):
            continue
        person, views = r
        X_model = body.landmarks(qs[f])[body_idx]  # where the model puts the detector's keypoints
        X_joint = body.keypoints(qs[f])[body_idx]  # its joint centres
        X_tri = person.points[det_idx]
        hip_ref = person.points[[DETECTOR_NAMES.index("RHip"), DETECTOR_NAMES.index("LHip")]].mean(0)
        hip_model = body.keypoints(qs[f])[body.keypoint_names.index("Hip")]
        on_him.append(float(np.linalg.norm(hip_ref - hip_model)) < 0.25)
        for n, cand in views.items():
            cam = rig[n]
            ok = cand.confidence[det_idx] >= 0.5
            if not ok.any():
                continue
            u = cand.keypoints[det_idx][ok]
            model_d += list(np.linalg.norm(cam.project(X_model[ok]) - u, axis=1))
            joint_d += list(np.linalg.norm(cam.project(X_joint[ok]) - u, axis=1))
            good = ok & np.isfinite(X_tri).all(1)
            if good.any():
                tri_d += list(
                    np.linalg.norm(cam.project(X_tri[good]) - cand.keypoints[det_idx][good], axis=1)
                )
    return {
        "model_px": float(np.median(model_d)) if model_d else float("nan"),
        "model_joint_px": float(np.median(joint_d)) if joint_d else float("nan"),
        "triangulated_px": float(np.median(tri_d)) if tri_d else float("nan"),
        "on_him": float(np.mean(on_him)) if on_him else 0.0,
        "reference_frames": len(on_him),
    }


def calibration_line(cal: dict) -> str:
    """One line on what a run's calibration fitted (run.json's ``calibration`` entry)."""
    if not cal:
        return "no calibration entry in run.json"
    before = np.median(cal.get("disagreement_before") or [np.nan])
    after = np.median(cal.get("disagreement_after") or [np.nan])
    return (
        f"{cal.get('seconds_total', float('nan')):.1f} s (solver {cal.get('seconds', float('nan')):.1f} s), "
        f"{cal.get('iterations')} iterations, frames "
        f"{cal.get('frames')}, median disagreement of its frames {before:.3f} -> {after:.3f}; "
        f"fitted factors (1 = the start body): "
        + ", ".join(f"{k} {v:.3f}" for k, v in cal.get("factors", {}).items())
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--take", help="the extracted Demo_MultiPerson folder")
    ap.add_argument("--wheel", help="pose2sim-0.10.49-py3-none-any.whl")
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--out", default=None, help="keep the result folders here")
    ap.add_argument("--variants", default="both,chamfer,keypoints")
    ap.add_argument(
        "--landmarks", action="store_true", help="RunOptions(landmarks=True): place the detector's landmarks"
    )
    ap.add_argument("--keypoint-weight", type=float, default=None, help="SolverOptions.keypoint_weight")
    ap.add_argument("--fast-distances", action="store_true",
                    help="EvidenceOptions(exact_distances=False): OpenCV's 5x5 chamfer mask")  # fmt: skip
    ap.add_argument("--look-ahead", action="store_true",
                    help="RunOptions(look_ahead=True): frame i + 1's segmenter run beside frame i's fit")  # fmt: skip
    ap.add_argument("--opencv-kernels", action="store_true",
                    help="EvidenceOptions(compiled_kernels=False): OpenCV's calls instead of the compiled "
                         "signed map (the same evidence; to time the kernels)")  # fmt: skip
    ap.add_argument(
        "--calibrate",
        nargs="?",
        const="shape",
        choices=("shape", "taper"),
        help="also run each variant with the subject's shape calibrated first (RunOptions.calibrate='on'); "
        "'taper': with the limb cones' tapers too (RunOptions.calibrate_taper)",
    )
    args = ap.parse_args()
    take = demo_take(args)
    with open_take(take) as opened:
        rig = opened.rig
    out = Path(args.out or tempfile.mkdtemp(prefix="bench_real_"))
    t0 = time.perf_counter()
    found = cached_detections(take, rig, args.frames, out)
    ref = reference(rig, found)
    ref_s = time.perf_counter() - t0
    base = (
        SolverOptions()
        if args.keypoint_weight is None
        else SolverOptions(keypoint_weight=args.keypoint_weight)
    )
    variants = {
        "both": base,
        "chamfer": replace(base, keypoints=False),
        "keypoints": replace(base, chamfer=False, min_points=0),
    }
    rows = []
    calibrations: dict[str, dict] = {}
    runs = [(v, "off") for v in args.variants.split(",")]
    if args.calibrate:
        runs += [(v, "on") for v in args.variants.split(",")]
    for variant, calibrate in runs:
        options = RunOptions(  # defaults: auto scale, 2 workers
            tracker=TrackerOptions(solver=variants[variant]),
            calibrate=calibrate,
            calibrate_taper=args.calibrate == "taper",
            landmarks=args.landmarks,
            look_ahead=args.look_ahead,
            evidence=EvidenceOptions(
                exact_distances=not args.fast_distances, compiled_kernels=not args.opencv_kernels
            ),
        )
        suffix = {"off": "", "on": "+calibrated"}[calibrate] + ("+taper" if args.calibrate == "taper" else "")
        name = variant + suffix if calibrate == "on" else variant
        folder = out / name
        t = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            summary = track_take(take, folder, options=options, frames=args.frames)
        wall = time.perf_counter() - t
        body = Body.from_urdf(folder / "body.urdf")
        _, qs, _ = read_q_csv(folder / "q.csv")
        d = keypoint_distances(rig, body, qs, ref)
        import csv

        with open(folder / "frames.csv", newline="") as f:
            dis = [float(r["disagreement"]) for r in csv.DictReader(f) if r.get("disagreement")]
        rows.append((name, summary, d, float(np.median(dis)) if dis else float("nan"), wall))
        if calibrate == "on":
            cal = json.loads((folder / "run.json").read_text()).get("calibration", {})
            calibrations[name] = cal
    print(
        f"machine: {platform.node()} {platform.processor() or platform.machine()}, python {platform.python_version()}"
    )
    print(
        f"take: {take} ({len(rig)} cameras, {args.frames} frames), image scale auto, {RunOptions().workers} workers"
    )
    print(f"reference (whole-image detection + robust triangulation per frame): {ref_s:.1f} s, "
          f"{sum(r is not None for r in ref)} of {len(ref)} frames triangulated")  # fmt: skip
    print()
    print(
        "| fit | on him | flagged | median disagreement | model kp - detector (px) | model joint centres - detector (px) "
        "| triangulated kp - detector (px) | fps end to end | fps frame loop |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name, s, d, dis, wall in rows:
        print(
            f"| {name} | {100 * d['on_him']:.0f}% | {s['flagged_frames']} of {s['frames']} | {dis:.3f} | "
            f"{d['model_px']:.1f} | {d['model_joint_px']:.1f} | {d['triangulated_px']:.1f} | {s['frames'] / wall:.2f} | {s['fps']:.2f} |"
        )
    for name, cal in calibrations.items():
        print(f"\n{name}: {calibration_line(cal)}")
    (out / "bench_real_video.json").write_text(
        json.dumps(
            [
                {
                    "fit": n,
                    "summary": s,
                    "distances": d,
                    "disagreement": dis,
                    "wall_s": w,
                    **({"calibration": calibrations[n]} if n in calibrations else {}),
                }
                for n, s, d, dis, w in rows
            ],
            indent=2,
        )
    )
    print(f"\nresults in {out}")


if __name__ == "__main__":
    main()
