"""Benchmark: the segmenter's options on real video, for speed and for quality.

On a tracked result of the real take (``--result``: a ``tracker track`` folder of it, whose
poses give each frame's predicted boxes), every option segments the same crops (the frame
loop's: ``SegmenterEvidence.crop_box`` around the body's box at the tracked pose) of the
first ``--frames`` frames of every camera. Per option:

- ms per view: the model's call alone (median over the calls, the first few left out), on
  the processing-scale images the tracker uses;
- on the subject: the views whose detection passes the frame loop's subject check (its box
  against the predicted box, its keypoints against the predicted ones:
  ``SegmenterEvidence._is_subject``); a view that fails it costs the loop a second detection;
- mask IoU against the reference, over the views where the option is on the subject: the
  reference is the subject's mask as the frame loop finds it with the pose model in image mode
  (the heavier one: the person detector then the landmarks on every call; someone else found
  is painted over and the crop searched again), median and p10;
- keypoints: whether the option gives them (the fit's keypoint term and the subject check).

The options: the pose model (MediaPipe Pose, the one shipped: ``pose_landmark_full``) in
image and in video mode (video skips the detector), at crop sides 192 / 256 / 384 px; the
light mask-only model (MediaPipe selfie segmentation, general and landscape). MediaPipe's
lighter and heavier pose models are not in the wheel (they download at run time, which the
tracker never does): the bench says whether they are present.

What each setting costs the whole command, and the held-out camera's figures, are measured
by ``bench/bench_user_path.py --cli-args "--keypoints-every K"`` and
``bench/bench_heldout_view.py --keypoints-every K``.

    python bench/bench_segmenter.py --take Pose2Sim/Demo_MultiPerson --result DIR [--frames 30]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
import warnings
from pathlib import Path

import numpy as np

from tracker.body import Body
from tracker.evidence.mask_segmenter import GENERAL, LANDSCAPE, MediaPipeMaskSegmenter, has_keypoints
from tracker.evidence.segmented import SegmenterEvidence
from tracker.evidence.segmenter import MediaPipeSegmenter
from tracker.io.qcsv import read_q_csv
from tracker.io.take import open_take
from tracker.track.segmenter_loop import predicted_keypoints
from tracker.track.tracker import Tracker

#: calls left out of each option's timing (graph warm-up)
WARMUP = 4


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two masks (nonzero = person); NaN when both are empty."""
    a, b = a > 0, b > 0
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else float("nan")


def shipped_pose_models() -> list[str]:
    """The MediaPipe pose landmark models present in the installed wheel."""
    import mediapipe  # noqa: PLC0415 - optional extra "video"

    folder = Path(mediapipe.__file__).parent / "modules" / "pose_landmark"
    return sorted(p.name for p in folder.glob("pose_landmark_*.tflite"))


def crops(take: Path, result: Path, frames: int):
    """(images per frame, crops per frame and camera, rig) at the processing scale."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        opened = open_take(take, "auto")
    body = Body.from_urdf(result / "body.urdf")
    _, qs, _ = read_q_csv(result / "q.csv")
    n = min(frames, len(qs), len(opened.frames))
    tracker = Tracker(body, opened.rig, qs[0])
    ev = SegmenterEvidence(MediaPipeMaskSegmenter())  # crop_box only
    images = [opened.frames.read(i) for i in range(n)]
    rois = []
    for i in range(n):
        boxes = tracker.predicted_boxes(qs[i])
        predicted = predicted_keypoints(tracker, opened.rig, qs[i])
        rois.append(
            {
                c: (ev.crop_box(b, opened.rig[c].size), b, predicted[c])
                for c, b in boxes.items()
                if b is not None
            }
        )
    ev.segmenter.close()
    rig = opened.rig
    opened.close()
    return images, rois, rig


def run_option(make, images, rois, checker: SegmenterEvidence) -> tuple[list[float], dict]:
    """(seconds per call, {(frame, camera): the full mask when on the subject, else None}) of one
    option, one model per camera (video mode: each camera's frames in order)."""
    models = {}
    times, masks = [], {}
    for i, per in enumerate(images):
        for c, (roi, box, predicted) in rois[i].items():
            model = models.get(c) or models.setdefault(c, make())
            t0 = time.perf_counter()
            det = model.detect(per[c], roi)
            times.append(time.perf_counter() - t0)
            on = det is not None and checker._is_subject(det, box, predicted if has_keypoints(det) else None)
            masks[(i, c)] = det.full_mask((per[c].shape[1], per[c].shape[0])) if on else None
    for model in models.values():
        model.close()
    return times, masks


def reference_masks(images, rois, checker: SegmenterEvidence) -> dict:
    """{(frame, camera): the subject's full mask} as the frame loop finds it in image mode."""
    out = {}
    for i, per in enumerate(images):
        for c, (_, box, predicted) in rois[i].items():
            det, _ = checker.detect(per[c], box, predicted)
            out[(i, c)] = None if det is None else det.full_mask((per[c].shape[1], per[c].shape[0]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--take", type=Path, required=True, help="the extracted Demo_MultiPerson folder")
    ap.add_argument("--result", type=Path, required=True, help="a tracker track result folder of that take")
    ap.add_argument("--frames", type=int, default=30)
    args = ap.parse_args()
    images, rois, rig = crops(args.take, args.result, args.frames)
    checker = SegmenterEvidence(MediaPipeSegmenter(max_side=384))  # the loop's subject check, image mode
    reference = reference_masks(images, rois, checker)
    options = [
        ("pose, image mode, 384 px", lambda: MediaPipeSegmenter(max_side=384), True),
        (
            "pose, video mode, 384 px (the default)",
            lambda: MediaPipeSegmenter(max_side=384, video=True),
            True,
        ),
        ("pose, video mode, 256 px", lambda: MediaPipeSegmenter(max_side=256, video=True), True),
        ("pose, video mode, 192 px", lambda: MediaPipeSegmenter(max_side=192, video=True), True),
        ("pose, image mode, 192 px", lambda: MediaPipeSegmenter(max_side=192), True),
        ("mask only, selfie general", lambda: MediaPipeMaskSegmenter(GENERAL), False),
        ("mask only, selfie landscape", lambda: MediaPipeMaskSegmenter(LANDSCAPE), False),
    ]
    print(f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, load {os.getloadavg()[0]:.1f}")  # fmt: skip
    sizes = sorted({(r.width, r.height) for per in rois for r, _, _ in per.values()})
    print(f"take: {args.take}, {len(images)} frames x {len(rig)} cameras at {rig[0].size[0]}x{rig[0].size[1]} px; "
          f"crops {sizes[0][0]}x{sizes[0][1]} to {sizes[-1][0]}x{sizes[-1][1]} px")  # fmt: skip
    print(
        f"pose models in the wheel: {', '.join(shipped_pose_models())} (lite / heavy: download at run time, not used)"
    )
    rows = []
    for name, make, keypoints in options:
        times, masks = run_option(make, images, rois, checker)
        scores = [
            iou(m, reference[k]) for k, m in masks.items() if m is not None and reference.get(k) is not None
        ]
        scores = [v for v in scores if np.isfinite(v)]
        on = sum(m is not None for m in masks.values())
        rows.append((name, 1000 * float(np.median(times[WARMUP:])), scores, on, len(masks), keypoints))
        print(f"  {name}: done", flush=True)
    checker.segmenter.close()
    ref_ms = rows[0][1]
    print()
    print(f"reference: the subject's mask in image mode with the loop's subject check, found in "
          f"{sum(m is not None for m in reference.values())} of {len(reference)} views")  # fmt: skip
    print("| option | ms per view (median) | / image mode 384 px | on the subject | mask IoU vs reference "
          "(median / p10) | keypoints |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for name, ms, scores, on, total, keypoints in rows:
        med = np.median(scores) if scores else float("nan")
        p10 = np.percentile(scores, 10) if scores else float("nan")
        print(f"| {name} | {ms:.1f} | {ms / ref_ms:.2f} | {on} / {total} | {med:.3f} / {p10:.3f} | "
              f"{'yes' if keypoints else 'no'} |")  # fmt: skip


if __name__ == "__main__":
    main()
