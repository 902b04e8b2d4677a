"""Benchmark: the segmenter's options on real video, for speed and for quality.

On a tracked result of the real take (``--result``: a ``tracker track`` folder of it, whose
poses give each frame's predicted boxes), every option segments the same crops (the frame
loop's: ``SegmenterEvidence.crop_box`` around the body's box at the tracked pose) of the
first ``--frames`` frames of every camera. Per option:

- ms per view: the model's call alone (median over the calls, the first few left out), on
  the processing-scale images the tracker uses;
- mask IoU against the reference: the pose model in image mode (the heavier one: the person
  detector then the landmarks on every call), on the same crop, median and p10 over the views;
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
from tracker.evidence.mask_segmenter import GENERAL, LANDSCAPE, MediaPipeMaskSegmenter
from tracker.evidence.segmented import SegmenterEvidence
from tracker.evidence.segmenter import MediaPipeSegmenter
from tracker.io.qcsv import read_q_csv
from tracker.io.take import open_take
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
        rois.append({c: ev.crop_box(b, opened.rig[c].size) for c, b in boxes.items() if b is not None})
    ev.segmenter.close()
    rig = opened.rig
    opened.close()
    return images, rois, rig


def run_option(make, images, rois) -> tuple[list[float], dict]:
    """(seconds per call, {(frame, camera): full mask or None, keypoints?}) of one option."""
    models = {}
    times, masks = [], {}
    for i, per in enumerate(images):
        for c, roi in rois[i].items():
            model = models.get(c) or models.setdefault(c, make())  # one per camera (video mode)
            t0 = time.perf_counter()
            det = model.detect(per[c], roi)
            times.append(time.perf_counter() - t0)
            if det is None:
                masks[(i, c)] = None
            else:
                masks[(i, c)] = det.full_mask((per[c].shape[1], per[c].shape[0]))
    for model in models.values():
        model.close()
    return times, masks


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--take", type=Path, required=True, help="the extracted Demo_MultiPerson folder")
    ap.add_argument("--result", type=Path, required=True, help="a tracker track result folder of that take")
    ap.add_argument("--frames", type=int, default=30)
    args = ap.parse_args()
    images, rois, rig = crops(args.take, args.result, args.frames)
    options = [
        ("pose, image mode, 384 px (reference)", lambda: MediaPipeSegmenter(max_side=384), True),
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
    sizes = sorted({(r.width, r.height) for per in rois for r in per.values()})
    print(f"take: {args.take}, {len(images)} frames x {len(rig)} cameras at {rig[0].size[0]}x{rig[0].size[1]} px; "
          f"crops {sizes[0][0]}x{sizes[0][1]} to {sizes[-1][0]}x{sizes[-1][1]} px")  # fmt: skip
    print(
        f"pose models in the wheel: {', '.join(shipped_pose_models())} (lite / heavy: download at run time, not used)"
    )
    reference = None
    rows = []
    for name, make, keypoints in options:
        times, masks = run_option(make, images, rois)
        if reference is None:
            reference = masks
        scores = [
            iou(m, reference[k]) for k, m in masks.items() if m is not None and reference.get(k) is not None
        ]
        scores = [s for s in scores if np.isfinite(s)]
        found = sum(m is not None for m in masks.values())
        rows.append((name, 1000 * float(np.median(times[WARMUP:])), scores, found, len(masks), keypoints))
        print(f"  {name}: done", flush=True)
    ref_ms = rows[0][1]
    print()
    print(
        "| option | ms per view (median) | / reference | mask IoU vs reference (median / p10) | views found | keypoints |"
    )
    print("|---|---|---|---|---|---|")
    for name, ms, scores, found, total, keypoints in rows:
        med = np.median(scores) if scores else float("nan")
        p10 = np.percentile(scores, 10) if scores else float("nan")
        print(f"| {name} | {ms:.1f} | {ms / ref_ms:.2f} | {med:.3f} / {p10:.3f} | {found} / {total} | "
              f"{'yes' if keypoints else 'no'} |")  # fmt: skip


if __name__ == "__main__":
    main()
