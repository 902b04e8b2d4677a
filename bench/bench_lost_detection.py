"""Benchmark: how well the silhouette disagreement and the `unexplained` check detect lost frames.

Reads the tracking runs that ``bench/bench_tracking.py`` leaves in ``--work`` (per clip: the full
tracker, and the variants without the lost-limb search, which lose limbs), and for every
``--every``-th frame measures, at the run's output pose and with the evidence the tracker would
build around it: the silhouette disagreement (``tracker.fit.limbs``, fraction of the observed area)
and ``Tracker.unexplained``, against the frame's MPJPE. Prints, for thresholds of each, the
fraction of lost frames (> 30 mm) caught and of good frames (< 15 mm) flagged.

    python bench/bench_lost_detection.py [--work bench_out/tracking] [--every 2]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from tracker.body import Body
from tracker.evidence.builder import EvidenceBuilder
from tracker.fit.limbs import LimbSearchOptions, silhouette_model
from tracker.io.qcsv import read_q_csv
from tracker.io.results import read_results
from tracker.io.take import open_take
from tracker.io.trc import read_trc
from tracker.pipeline.evaluation import evaluate_run
from tracker.track.tracker import Tracker

VARIANTS = ("sliding", "no_limb_search", "paper_map_no_limb_search")


def measure(take: Path, out: Path, every: int) -> list[tuple[float, float, float]]:
    """(MPJPE mm, unexplained, disagreement) per measured frame of one run."""
    res = read_results(out)
    ev = evaluate_run(res, read_trc(take / "truth.trc"), read_q_csv(take / "truth_q.csv"))
    body = Body.from_urdf(out / "body.urdf")
    opened = open_take(take)
    rig, frames = opened.rig, opened.frames
    _, qs, _ = read_q_csv(out / "q.csv")
    builder = EvidenceBuilder.from_take(frames, use_masks=False)
    tracker = Tracker(body, rig, qs[0])
    options = LimbSearchOptions()
    rows = []
    for i in range(0, len(qs), every):
        evidence = builder.take_frame(frames, i, tracker.predicted_boxes(qs[i]))
        per = [evidence[n] for n in rig.names]
        model = silhouette_model(body, rig, per, options)
        rows.append(
            (
                float(ev.per_frame_mm[i]),
                tracker.unexplained(qs[i], per),
                model.disagreement(qs[i]) / max(model.area, 1),
            )
        )
    builder.close()
    frames.close()
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", default="bench_out/tracking")
    parser.add_argument("--clips", nargs="+", default=["walk", "run", "kick", "punch", "dance_a"])
    parser.add_argument("--every", type=int, default=2)
    args = parser.parse_args()
    rows = []
    for clip in args.clips:
        for variant in VARIANTS:
            out = Path(args.work) / clip / variant
            if (out / "q.csv").is_file():
                rows += measure(Path(args.work) / clip / "take", out, args.every)
    a = np.array(rows)
    lost, good = a[:, 0] > 30.0, a[:, 0] < 15.0
    print(f"# bench_lost_detection: {len(a)} frames of {', '.join(VARIANTS)} runs, every {args.every}th; "
          f"lost (> 30 mm) {lost.sum()}, good (< 15 mm) {good.sum()}")  # fmt: skip
    print(f"{'test':<28} {'lost caught':>11} {'good flagged':>12}")
    for thr in (0.07, 0.08, 0.09, 0.10):
        print(
            f"{f'unexplained > {thr:.2f}':<28} {np.mean(a[lost, 1] > thr):11.2f} {np.mean(a[good, 1] > thr):12.3f}"
        )
    for thr in (0.02, 0.03, 0.04, 0.05):
        print(
            f"{f'disagreement > {thr:.2f}':<28} {np.mean(a[lost, 2] > thr):11.2f} {np.mean(a[good, 2] > thr):12.3f}"
        )
    q = np.quantile(a[good, 2], [0.5, 0.9, 0.99])
    print(f"disagreement of good frames: median {q[0]:.4f}, 90% {q[1]:.4f}, 99% {q[2]:.4f}")


if __name__ == "__main__":
    main()
