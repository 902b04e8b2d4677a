"""A held-out camera on real video: the tracker against keypoint triangulation, where neither saw.

The Pose2Sim demo take has no ground truth, and a detector's keypoints in the views a method
used cannot rank it against triangulation: triangulation fits exactly those detections, point
by point. So one camera is left out of both:
- the tracker runs on the other cameras only (``tracker track --cameras``: automatic start,
  segmenter silhouettes, keypoint term; every default);
- keypoint triangulation, the pipeline a Pose2Sim user runs, gets the same cameras' detections
  (every person on the whole image, ``Segmenter.detect_people``; the subject triangulated
  robustly and followed from frame to frame: ``bench_real_video.reference``);
- both are projected into the left-out camera and compared with its detector's keypoints of the
  subject: the detection the four-view reference chose there (frames where it used that view;
  detections of confidence >= 0.5).
Both methods start from the same person: the four-view reference's subject at frame 0 (with
three views, the person nearest where the cameras aim can be someone else: ``--subject-near``
and ``reference(near=...)`` give both his frame-0 pelvis). Each camera is left out in turn. A
frame where the three-view triangulation finds no subject
is counted as missed for it (and left out of its median).

"On him": the pelvis within 0.25 m of the four-view reference's (whose own misses, where it
jumps to the bystander, count against both). Also given, as a cross-check in 3-D: the distance of each method's keypoints to the four-view
triangulation (which shares three of its four views with the triangulation being checked, so it
favours that method).

    python bench/bench_heldout_view.py --take Pose2Sim/Demo_MultiPerson [--frames 100]
        [--out DIR (keeps the detections cache and the result folders)] [--left-out cam01,...]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_real_video import cached_detections, demo_take, reference  # noqa: E402

from tracker.body import Body  # noqa: E402
from tracker.body.keypoint_names import DETECTOR_NAMES, SWAP  # noqa: E402
from tracker.camera.rig import Rig  # noqa: E402
from tracker.io.qcsv import read_q_csv  # noqa: E402
from tracker.io.take import open_take  # noqa: E402
from tracker.pipeline.options import RunOptions  # noqa: E402
from tracker.pipeline.track_take import track_take  # noqa: E402

MIN_CONFIDENCE = 0.5


def swap_tolerant_px(
    cam, X: np.ndarray, u: np.ndarray, conf: np.ndarray, det: list[int]
) -> tuple[np.ndarray, bool]:
    """Pixel distances of 3-D keypoints ``X`` (in ``det``'s order) to a detection, with the
    detection's left and right as they are or swapped, whichever gives the lower median (a
    detector may swap the sides of a whole body in one view); (distances, swapped)."""
    results = []
    for order, swapped in ((np.arange(len(SWAP)), False), (SWAP, True)):
        uu, cc = u[order][det], conf[order][det]
        ok = (cc >= MIN_CONFIDENCE) & np.isfinite(uu).all(1) & np.isfinite(X).all(1)
        d = np.linalg.norm(cam.project(X[ok]) - uu[ok], axis=1) if ok.any() else np.zeros(0)
        results.append((float(np.median(d)) if len(d) else np.inf, d, swapped))
    _, d, swapped = min(results, key=lambda r: r[0])  # a tie: the sides as they are
    return d, swapped


def held_out_distances(rig: Rig, left_out: str, body: Body, qs: np.ndarray, ref4, ref3) -> dict:
    """Pixel distances in camera ``left_out`` (model and three-view triangulation against its
    detection of the subject), and 3-D distances to the four-view triangulation (metres)."""
    names = [n for n in DETECTOR_NAMES if n in body.keypoint_names]
    det = [DETECTOR_NAMES.index(n) for n in names]
    bod = [body.keypoint_names.index(n) for n in names]
    cam = rig[left_out]
    model_px, tri_px, model_3d, tri_3d, model_on, tri_on = [], [], [], [], [], []
    hips = [DETECTOR_NAMES.index("RHip"), DETECTOR_NAMES.index("LHip")]
    per_kp = {n: ([], []) for n in names}
    frames = missed = 0
    model_tol, tri_tol, model_swapped, tri_swapped = [], [], 0, 0
    for f, r4 in enumerate(ref4):
        if r4 is None or f >= len(qs) or left_out not in r4[1]:
            continue
        frames += 1
        u, conf = r4[1][left_out].keypoints[det], r4[1][left_out].confidence[det]
        ok = (conf >= MIN_CONFIDENCE) & np.isfinite(u).all(1)
        X_model = body.landmarks(qs[f])[bod]  # the model's detector keypoints
        X_ref = r4[0].points[det]
        d = np.linalg.norm(cam.project(X_model[ok]) - u[ok], axis=1)
        model_px += list(d)
        full_u, full_c = r4[1][left_out].keypoints, r4[1][left_out].confidence
        dt, sw = swap_tolerant_px(cam, X_model, full_u, full_c, det)
        model_tol += list(dt)
        model_swapped += int(sw)
        for n, v in zip(np.array(names)[ok], d, strict=True):
            per_kp[n][0].append(v)
        good3 = np.isfinite(X_ref).all(1)
        model_3d += list(np.linalg.norm(X_model[good3] - X_ref[good3], axis=1))
        hip_ref = r4[0].points[hips].mean(0)
        model_on.append(
            np.linalg.norm(body.keypoints(qs[f])[body.keypoint_names.index("Hip")] - hip_ref) < 0.25
        )
        r3 = ref3[f]
        if r3 is None:
            missed += 1
            continue
        X_tri = r3[0].points[det]
        tri_on.append(np.linalg.norm(r3[0].points[hips].mean(0) - hip_ref) < 0.25)
        both = ok & np.isfinite(X_tri).all(1)
        d = np.linalg.norm(cam.project(X_tri[both]) - u[both], axis=1)
        tri_px += list(d)
        dt, sw = swap_tolerant_px(cam, X_tri, full_u, full_c, det)
        tri_tol += list(dt)
        tri_swapped += int(sw)
        for n, v in zip(np.array(names)[both], d, strict=True):
            per_kp[n][1].append(v)
        g = good3 & np.isfinite(X_tri).all(1)
        tri_3d += list(np.linalg.norm(X_tri[g] - X_ref[g], axis=1))

    def med(v):
        return float(np.median(v)) if len(v) else float("nan")

    return {
        "left_out": left_out,
        "frames": frames,
        "triangulation_missed_frames": missed,
        "model_px": med(model_px),
        "triangulated_px": med(tri_px),
        "model_px_p90": float(np.percentile(model_px, 90)) if model_px else float("nan"),
        "triangulated_px_p90": float(np.percentile(tri_px, 90)) if tri_px else float("nan"),
        "model_on_him": float(np.mean(model_on)) if model_on else 0.0,
        "triangulation_on_him": float(np.sum(tri_on)) / max(frames, 1),
        "model_mm_to_4view": 1e3 * med(model_3d),
        "triangulated_mm_to_4view": 1e3 * med(tri_3d),
        "per_keypoint_px": {n: (med(a), med(b)) for n, (a, b) in per_kp.items()},
        "model_px_tolerant": med(model_tol),
        "model_px_tolerant_p90": float(np.percentile(model_tol, 90)) if model_tol else float("nan"),
        "triangulated_px_tolerant": med(tri_tol),
        "triangulated_px_tolerant_p90": float(np.percentile(tri_tol, 90)) if tri_tol else float("nan"),
        "model_detector_swapped_frames": model_swapped,
        "triangulated_detector_swapped_frames": tri_swapped,
    }


def held_out_iou(take: Path, rig: Rig, left_out: str, body: Body, qs: np.ndarray) -> list[float | None]:
    """Per frame, the IoU of the tracker's silhouette in camera ``left_out`` (the cones drawn
    at its pose) with that view's segmenter mask (MediaPipe, image mode, around the model's box
    with its keypoints as the subject check); None where the segmenter finds no one there."""
    from tracker.contours.silhouette import SilhouetteModel
    from tracker.evidence.segmented import SegmenterEvidence
    from tracker.evidence.segmenter import MediaPipeSegmenter
    from tracker.track.segmenter_loop import predicted_keypoints
    from tracker.track.tracker import Tracker

    single = Rig((rig[left_out],))
    model = MediaPipeSegmenter()
    seg = SegmenterEvidence(model)
    trk = Tracker(body, single, qs[0])
    out = []
    with open_take(take, 1.0) as opened:
        for f, q in enumerate(qs):
            image = opened.frames.read(f)[left_out]
            ev = seg.frame({left_out: image}, trk.predicted_boxes(q), predicted_keypoints(trk, single, q))[
                left_out
            ]
            if ev is None or ev.empty:
                out.append(None)
                continue
            sil = SilhouetteModel(body, single, [ev])
            obs, drawn = sil.observed[0] > 0, sil.draw(q)[0] > 0
            out.append(float(np.count_nonzero(obs & drawn) / max(np.count_nonzero(obs | drawn), 1)))
    seg.close()
    model.close()
    return out


def worst_frames(
    rig: Rig, left_out: str, body: Body, qs: np.ndarray, ref4, n: int = 6
) -> list[tuple[int, float, str]]:
    """The ``n`` frames of the largest median pixel distance in the left-out view: (frame,
    median px, the keypoint farthest off)."""
    names = [k for k in DETECTOR_NAMES if k in body.keypoint_names]
    det = [DETECTOR_NAMES.index(k) for k in names]
    bod = [body.keypoint_names.index(k) for k in names]
    rows = []
    for f, r4 in enumerate(ref4):
        if r4 is None or f >= len(qs) or left_out not in r4[1]:
            continue
        u, conf = r4[1][left_out].keypoints[det], r4[1][left_out].confidence[det]
        ok = (conf >= MIN_CONFIDENCE) & np.isfinite(u).all(1)
        if not ok.any():
            continue
        d = np.linalg.norm(rig[left_out].project(body.landmarks(qs[f])[bod][ok]) - u[ok], axis=1)
        rows.append((f, float(np.median(d)), str(np.array(names)[ok][int(np.argmax(d))])))
    return sorted(rows, key=lambda r: -r[1])[:n]


def worst_sheet(
    take: Path, rig: Rig, left_out: str, body: Body, qs: np.ndarray, ref4, worst, path: Path
) -> None:
    """A PNG of the worst frames in the left-out view: the model's contours, its detector
    keypoints (red) and the view's detection of the subject (green), side by side."""
    import cv2

    from viz.overlay import label_image, overlay_images

    names = [k for k in DETECTOR_NAMES if k in body.keypoint_names]
    det = [DETECTOR_NAMES.index(k) for k in names]
    bod = [body.keypoint_names.index(k) for k in names]
    tiles = []
    with open_take(take, 1.0) as opened:
        for f, px, far in worst:
            image = opened.frames.read(f)[left_out]
            tile = overlay_images(body, qs[f], rig, {left_out: image})[left_out]
            r = max(3, tile.shape[0] // 200)
            for u in rig[left_out].project(body.landmarks(qs[f])[bod]):
                if np.isfinite(u).all():
                    cv2.circle(tile, (int(u[0]), int(u[1])), r, (0, 0, 255), -1)
            u, conf = ref4[f][1][left_out].keypoints[det], ref4[f][1][left_out].confidence[det]
            for v in u[(conf >= MIN_CONFIDENCE) & np.isfinite(u).all(1)]:
                cv2.circle(tile, (int(v[0]), int(v[1])), r, (0, 200, 0), -1)
            h = 640
            tile = cv2.resize(tile, (int(tile.shape[1] * h / tile.shape[0]), h), interpolation=cv2.INTER_AREA)
            tiles.append(label_image(tile, f"{left_out} frame {f}: {px:.0f} px, worst {far}"))
    if tiles:
        cv2.imwrite(str(path), np.concatenate(tiles, axis=1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--take", help="the extracted Demo_MultiPerson folder")
    ap.add_argument("--wheel", help="pose2sim-0.10.49-py3-none-any.whl")
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--out", default=None, help="keep the detections cache and result folders here")
    ap.add_argument(
        "--landmarks", action="store_true", help="RunOptions(landmarks=True): place the detector's landmarks"
    )
    ap.add_argument(
        "--keypoints-every", type=int, default=RunOptions.keypoints_every,
        help="RunOptions.keypoints_every: the pose model on one frame in K per view, a light mask model between",
    )  # fmt: skip
    ap.add_argument("--left-out", default=None, help="cameras to leave out in turn (default: each)")
    ap.add_argument(
        "--reuse", action="store_true", help="use the result folders already in --out (no tracking)"
    )
    args = ap.parse_args()
    take = demo_take(args)
    with open_take(take) as opened:
        rig = opened.rig
    out = Path(args.out or tempfile.mkdtemp(prefix="bench_heldout_"))
    found = cached_detections(take, rig, args.frames, out)
    ref4 = reference(rig, found)
    first = next(r for r in ref4 if r is not None)[0]
    hips = [DETECTOR_NAMES.index("RHip"), DETECTOR_NAMES.index("LHip")]
    subject = first.points[hips].mean(0)
    rows = []
    for k in args.left_out.split(",") if args.left_out else rig.names:
        kept = tuple(n for n in rig.names if n != k)
        sub = Rig(tuple(rig[n] for n in kept))
        ref3 = reference(sub, [{n: per[n] for n in kept} for per in found], near=subject)
        folder = out / (
            f"without_{k}"
            + ("_landmarks" if args.landmarks else "")
            + (f"_every{args.keypoints_every}" if args.keypoints_every != 1 else "")
        )
        t = time.perf_counter()
        if args.reuse and (folder / "summary.json").is_file():
            summary, wall = json.loads((folder / "summary.json").read_text()), float("nan")
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                summary = track_take(
                    take,
                    folder,
                    options=RunOptions(
                        cameras=kept,
                        subject_near=tuple(subject),
                        landmarks=args.landmarks,
                        keypoints_every=args.keypoints_every,
                    ),
                    frames=args.frames,
                    force=True,
                )
            wall = time.perf_counter() - t
        body = Body.from_urdf(folder / "body.urdf")
        _, qs, _ = read_q_csv(folder / "q.csv")
        d = held_out_distances(rig, k, body, qs, ref4, ref3)
        ious = [v for v in held_out_iou(take, rig, k, body, qs) if v is not None]
        d.update(flagged=summary["flagged_frames"], wall_s=wall, worst=worst_frames(rig, k, body, qs, ref4),
                 iou=float(np.median(ious)) if ious else float("nan"),
                 iou_p10=float(np.percentile(ious, 10)) if ious else float("nan"))  # fmt: skip
        worst_sheet(take, rig, k, body, qs, ref4, d["worst"][:4], out / f"worst_{folder.name}.png")
        rows.append(d)
    print(
        f"machine: {platform.node()} {platform.processor() or platform.machine()}, python {platform.python_version()}"
    )
    print(
        f"take: {take} ({len(rig)} cameras, {args.frames} frames, keypoints every {args.keypoints_every}); "
        "each row: one camera left out of both methods"
    )
    print()
    print(
        "| left out | frames | tracker px (median / p90) | triangulation px (median / p90) | triangulation missed "
        "| tracker mm to 4-view | triangulation mm to 4-view | on him: tracker / triangulation | flagged | tracker s "
        "| silhouette IoU in the left-out view (median / p10) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for d in rows:
        print(
            f"| {d['left_out']} | {d['frames']} | {d['model_px']:.1f} / {d['model_px_p90']:.0f} | "
            f"{d['triangulated_px']:.1f} / {d['triangulated_px_p90']:.0f} | {d['triangulation_missed_frames']} | "
            f"{d['model_mm_to_4view']:.0f} | {d['triangulated_mm_to_4view']:.0f} | "
            f"{100 * d['model_on_him']:.0f}% / {100 * d['triangulation_on_him']:.0f}% | {d['flagged']} | {d['wall_s']:.0f} | "
            f"{d['iou']:.2f} / {d['iou_p10']:.2f} |"
        )
    print(
        "\nwith the left-out view's detection taken with its sides as they are or swapped, whichever fits "
        "(frames where the swap fitted better: the detector or the method swapped left and right):"
    )
    print(
        "| left out | tracker px (median / p90) | its frames swapped | triangulation px (median / p90) | its frames swapped |"
    )
    print("|---|---|---|---|---|")
    for d in rows:
        print(
            f"| {d['left_out']} | {d['model_px_tolerant']:.1f} / {d['model_px_tolerant_p90']:.0f} | "
            f"{d['model_detector_swapped_frames']} | {d['triangulated_px_tolerant']:.1f} / "
            f"{d['triangulated_px_tolerant_p90']:.0f} | {d['triangulated_detector_swapped_frames']} |"
        )
    print("\nthe worst frames of each row (frame: median px, the keypoint farthest off):")
    for d in rows:
        print(f"  without {d['left_out']}: " + ", ".join(f"{f}: {v:.0f} ({k})" for f, v, k in d["worst"]))
    names = list(rows[0]["per_keypoint_px"]) if rows else []
    print("\nper keypoint, median over the left-out cameras' rows (tracker / triangulation, px):")
    for n in names:
        a = np.nanmedian([d["per_keypoint_px"][n][0] for d in rows])
        b = np.nanmedian([d["per_keypoint_px"][n][1] for d in rows])
        print(f"  {n}: {a:.1f} / {b:.1f}")
    (out / "bench_heldout_view.json").write_text(json.dumps(rows, indent=2))
    print(f"\nresults in {out}")


if __name__ == "__main__":
    main()
