"""Benchmark of the image-evidence pipeline: 6 cameras, 640x480, one synthetic person.

Per frame and for all cameras: silhouette (per-pixel Gaussian background, shadow test, clean-up)
+ edges (Canny inside the dilated silhouette, plus its boundary) + chamfer map (its gradient
maps are made on first use, which the frame loop never needs), on the whole image (the
baseline) and in the region of interest (predicted box + margin); then bilinear sampling of
4,000 points. Prints the machine, the settings, the median of several runs and the ratio
region-of-interest / whole image. Target: <= 10 ms per frame with the region. The stage rows
time the compiled segmentation and signed map against their OpenCV references
(``segment(..., compiled=False)``, ``signed_chamfer_from_crops(..., compiled=False)``),
interleaved, on one OpenCV thread.

Run: ``python bench/bench_evidence.py [--repeats 30] [--workers 2]``
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from dataclasses import replace

import cv2
import numpy as np

from tracker.evidence import (
    EvidenceBuilder,
    EvidenceOptions,
    GaussianBackground,
    Roi,
    chamfer_from_crops,
    clean_mask,
    detect_edges,
    signed_chamfer_from_crops,
)

WIDTH, HEIGHT = 640, 480
N_CAMERAS = 6
N_POINTS = 4000
NOISE = 3.0  # grey levels, per channel


def textured_background(rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) float32 scene: low-frequency blotches, fine texture and stripes."""
    shape = (HEIGHT, WIDTH, 3)
    low = cv2.GaussianBlur(rng.normal(0, 1, shape).astype(np.float32), (0, 0), 8) * 220
    fine = cv2.GaussianBlur(rng.normal(0, 1, shape).astype(np.float32), (0, 0), 1.5) * 40
    stripes = 15 * np.sin(np.arange(WIDTH, dtype=np.float32) / 9.0)[None, :, None]
    return np.clip(np.float32([120, 125, 115]) + low + fine + stripes, 20, 235)


def person_layers(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Coverage (H, W) in [0, 1] of a person, colour (H, W, 3), and a soft floor shadow (H, W)."""
    cx = rng.uniform(250, 390)
    top = rng.uniform(60, 90)
    scale = rng.uniform(0.85, 1.05)
    canvas = np.zeros((HEIGHT * 4, WIDTH * 4), np.uint8)  # 4x supersampled, then averaged
    colour = np.zeros((HEIGHT * 4, WIDTH * 4, 3), np.uint8)

    def p(x, y):
        return (int(round(4 * (cx + scale * x))), int(round(4 * (top + scale * y))))

    parts = [  # (kind, points, thickness px, BGR)
        ("circle", [(0, 20)], 20, (150, 170, 210)),  # head
        ("ellipse", [(0, 100)], (38, 65), (190, 80, 40)),  # torso
        ("line", [(-15, 160), (-25, 250), (-30, 330)], 24, (110, 65, 45)),  # legs: denim
        ("line", [(15, 160), (25, 250), (35, 330)], 24, (100, 60, 42)),
        ("line", [(-35, 55), (-60, 120), (-70, 180)], 16, (190, 80, 40)),  # arm at the side
        ("line", [(35, 55), (20, 110), (-15, 125)], 16, (215, 105, 60)),  # arm across the torso
    ]
    for kind, pts, size, bgr in parts:
        for target, value in ((canvas, 255), (colour, bgr)):
            if kind == "circle":
                cv2.circle(target, p(*pts[0]), int(4 * scale * size), value, -1)
            elif kind == "ellipse":
                axes = (int(4 * scale * size[0]), int(4 * scale * size[1]))
                cv2.ellipse(target, p(*pts[0]), axes, 0, 0, 360, value, -1)
            else:
                poly = np.array([p(*q) for q in pts], np.int32)
                cv2.polylines(target, [poly], False, value, int(4 * scale * size))
    coverage = cv2.resize(canvas, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA) / 255.0
    rgb = cv2.resize(colour, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA).astype(np.float32)
    rgb = rgb / np.maximum(coverage[..., None], 1e-3)
    floor = np.zeros((HEIGHT, WIDTH), np.float32)
    feet = (int(cx + 60), int(top + scale * 335))
    cv2.ellipse(floor, feet, (int(80 * scale), int(14 * scale)), 0, 0, 360, 1.0, -1)
    shadow = cv2.GaussianBlur(floor, (0, 0), 5)
    return coverage.astype(np.float32), rgb, shadow


def noisy(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return np.clip(np.rint(image + rng.normal(0, NOISE, image.shape)), 0, 255).astype(np.uint8)


def make_cameras(rng: np.random.Generator):
    """Per camera: background model, one frame, the person's box (x0, y0, x1, y1), its mask."""
    cameras = {}
    for k in range(N_CAMERAS):
        scene = textured_background(rng)
        coverage, rgb, shadow = person_layers(rng)
        empty = [noisy(scene, rng) for _ in range(10)]
        lit = scene * (1 - 0.5 * shadow)[..., None]
        frame = noisy(lit * (1 - coverage[..., None]) + rgb * coverage[..., None], rng)
        truth = coverage > 0.5
        x, y, w, h = cv2.boundingRect(truth.astype(np.uint8))
        cameras[f"cam{k}"] = (GaussianBackground.from_frames(empty), frame, (x, y, x + w, y + h), truth)
    return cameras


def timings_ms(configs: dict, repeats: int) -> dict[str, tuple[float, float]]:
    """(median, min) wall time in ms of each callable, runs interleaved.

    Interleaving gives every configuration the same share of whatever else the machine is doing,
    so their ratios hold even when the absolute figures drift.
    """
    for fn in configs.values():
        fn()  # warm-up (allocations, thread pool)
    times: dict[str, list[float]] = {name: [] for name in configs}
    for _ in range(repeats):
        for name, fn in configs.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(1e3 * (time.perf_counter() - t0))
    return {name: (statistics.median(t), min(t)) for name, t in times.items()}


def with_cv2_threads(n: int, fn):
    """Run ``fn`` with OpenCV's own thread pool set to ``n`` threads, then restore it."""
    before = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        return fn()
    finally:
        cv2.setNumThreads(before)


def median_ms(fn, repeats: int) -> float:
    return timings_ms({"fn": fn}, repeats)["fn"][0]


def stage_times(cameras, options: EvidenceOptions, repeats: int) -> dict[str, float]:
    """Median time of each stage summed over the cameras, region of interest, ms per frame."""
    stages = {"segment": 0.0, "segment, OpenCV reference": 0.0, "clean-up": 0.0, "edges": 0.0}
    stages.update({"chamfer": 0.0, "chamfer, OpenCV reference": 0.0})
    for model, frame, bbox, _ in cameras.values():
        roi = Roi.from_bbox(bbox, options.margin, (WIDTH, HEIGHT))
        raw = model.segment(frame, roi)
        sil = clean_mask(raw, options.silhouette)
        edges = detect_edges(roi.crop(frame), sil, options.edges)
        # the compiled kernels and their OpenCV references, interleaved, on one OpenCV thread
        configs = {
            "segment": lambda m=model, f=frame, r=roi: m.segment(f, r),
            "segment, OpenCV reference": lambda m=model, f=frame, r=roi: m.segment(f, r, compiled=False),
        }
        if options.subpixel:
            configs["chamfer"] = lambda s=sil, e=edges, r=roi: signed_chamfer_from_crops(s, e, r)
            configs["chamfer, OpenCV reference"] = lambda s=sil, e=edges, r=roi: signed_chamfer_from_crops(
                s, e, r, compiled=False
            )
        else:
            configs["chamfer"] = lambda s=sil, e=edges, r=roi: chamfer_from_crops(s, e, r)
        for name, (ms, _) in with_cv2_threads(1, lambda c=configs: timings_ms(c, repeats)).items():
            stages[name] += ms
        stages["clean-up"] += median_ms(lambda r=raw: clean_mask(r, options.silhouette), repeats)
        stages["edges"] += median_ms(
            lambda f=frame, s=sil, r=roi: detect_edges(r.crop(f), s, options.edges), repeats
        )
    return stages


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30, help="timed runs per figure")
    parser.add_argument("--workers", type=int, default=2, help="threads for the parallel row")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    cameras = make_cameras(rng)
    options = EvidenceOptions()
    images = {name: cam[1] for name, cam in cameras.items()}
    bboxes = {name: cam[2] for name, cam in cameras.items()}
    models = {name: cam[0] for name, cam in cameras.items()}
    serial = EvidenceBuilder(models, options)
    parallel = EvidenceBuilder(models, options, workers=args.workers)
    band3 = EvidenceBuilder(models, replace(options, edges=replace(options.edges, band=3)))
    paper = EvidenceBuilder(models, replace(options, subpixel=False))

    frame_times = timings_ms(
        {
            "full": lambda: serial.frame(images),
            "roi": lambda: serial.frame(images, bboxes),
            "full_threads": lambda: parallel.frame(images),
            "roi_threads": lambda: parallel.frame(images, bboxes),
            "roi_band3": lambda: band3.frame(images, bboxes),
            "roi_paper": lambda: paper.frame(images, bboxes),
            "roi_threads_cv1": lambda: with_cv2_threads(1, lambda: parallel.frame(images, bboxes)),
        },
        args.repeats,
    )

    evidence = serial.frame(images, bboxes)
    first = evidence["cam0"]
    x0, y0, x1, y1 = bboxes["cam0"]
    points = np.column_stack([rng.uniform(x0, x1, N_POINTS), rng.uniform(y0, y1, N_POINTS)])
    per_camera_points = [
        np.column_stack([rng.uniform(b[0], b[2], N_POINTS), rng.uniform(b[1], b[3], N_POINTS)])
        for b in bboxes.values()
    ]
    sample_times = timings_ms(
        {
            "one": lambda: first.sample(points),
            "all": lambda: [ev.sample(p) for ev, p in zip(evidence.values(), per_camera_points, strict=True)],
        },
        max(args.repeats, 100),
    )
    stages = stage_times(cameras, options, args.repeats)
    ious = []
    for name, ev in evidence.items():
        sil, truth = ev.full("silhouette") > 0, cameras[name][3]
        ious.append((sil & truth).sum() / (sil | truth).sum())
    roi_pixels = np.mean([ev.roi.width * ev.roi.height for ev in evidence.values()])
    for builder in (serial, parallel, band3, paper):
        builder.close()

    print("Image evidence benchmark (bench/bench_evidence.py)")
    print(f"machine   : {platform.platform()}, {platform.processor() or platform.machine()}")
    print(
        f"            python {platform.python_version()}, numpy {np.__version__}, "
        f"opencv {cv2.__version__}, CPUs {os.cpu_count()}, cv2 threads {cv2.getNumThreads()}"
    )
    print(
        f"settings  : {N_CAMERAS} cameras {WIDTH}x{HEIGHT} BGR, Gaussian background (shadow test on),"
        f" margin {options.margin:g} px, mean ROI {roi_pixels / 1e3:.0f} kpx "
        f"({100 * roi_pixels / (WIDTH * HEIGHT):.0f}% of the image), {args.repeats} interleaved runs"
    )
    print(f"check     : silhouette IoU against the drawn person, worst camera {min(ious):.3f}")
    print()
    full_ms = frame_times["full"][0]
    print(f"{'per frame, all cameras':52s} {'median':>8s} {'min':>8s} {'vs full':>8s}")
    rows = [
        ("silhouette+edges+chamfer, full", frame_times["full"], full_ms),
        ("silhouette+edges+chamfer, ROI", frame_times["roi"], full_ms),
        (f"  same, full, {args.workers} threads", frame_times["full_threads"], full_ms),
        (f"  same, ROI, {args.workers} threads", frame_times["roi_threads"], full_ms),
        (
            f"  same, ROI, {args.workers} threads, cv2 threads 1",
            frame_times["roi_threads_cv1"],
            full_ms,
        ),
        ("  same, ROI, edges band 3 px", frame_times["roi_band3"], full_ms),
        ("  same, ROI, the paper's map (one transform)", frame_times["roi_paper"], full_ms),
    ]
    rows += [(f"  ROI stage alone (hot cache): {name}", (ms, None), full_ms) for name, ms in stages.items()]
    rows += [
        (f"sample {N_POINTS} points, 1 camera", sample_times["one"], None),
        (f"sample {N_POINTS} points x {N_CAMERAS} cameras", sample_times["all"], None),
    ]
    for label, (median, fastest), base in rows:
        ratio = f"{median / base:8.2f}" if base else f"{'':8s}"
        low = f"{fastest:8.3f}" if fastest is not None else f"{'':8s}"
        print(f"{label:52s} {median:8.3f} {low} {ratio}")
    print()
    roi_ms = frame_times["roi"][0]
    best = min(roi_ms, frame_times["roi_threads"][0], frame_times["roi_threads_cv1"][0])
    verdict = "meets" if best <= 10.0 else "misses"
    print(
        f"ROI / full = {roi_ms / full_ms:.2f} (serial, medians); best ROI median {best:.2f} ms per "
        f"frame {verdict} the 10 ms target"
    )


if __name__ == "__main__":
    main()
