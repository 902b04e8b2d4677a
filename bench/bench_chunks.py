"""Benchmark: a long take tracked in chunks on a LocalCluster against the same take tracked in one go.

A 700-frame synthetic walk (the shipped clip forward, then backward, and so on, so the subject
stays inside the cameras' ring; 4 cameras 320x240, masks) is tracked in
the same run: sequentially (``track_take`` with ``tracker track``'s defaults, from truth.trc's
first frame), then by ``tracker.pipeline.chunks.track_chunked`` on a LocalCluster of one worker per core
(chunks of ``--chunk`` frames, ``--overlap`` frames of overlap, each chunk from truth.trc's
frame at its start; cluster start-up included). Printed: both MPJPEs against the truth and their
difference, the per-frame distance between the two runs' keypoints, every seam (frame, mean and
worst keypoint jump) and the wall times (speed-up = sequential / chunked).

    python bench/bench_chunks.py [--take DIR] [--frames 700] [--chunk 175] [--overlap 10] [--out /tmp/bench_chunks]
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import time
from pathlib import Path

import numpy as np

from tracker.io.results import read_results
from tracker.io.trc import Trc, read_trc
from tracker.pipeline.batch import connect
from tracker.pipeline.chunks import track_chunked
from tracker.pipeline.evaluation import evaluate_run
from tracker.pipeline.track_take import track_take
from tracker.synth.clip import shipped_clip, synthesise_take


def back_and_forth(trc: Trc, n_frames: int) -> Trc:
    """A clip played forward, then backward, ... for ``n_frames`` frames (no jump at the turns)."""
    cycle = np.concatenate([np.arange(trc.n_frames), np.arange(trc.n_frames - 2, 0, -1)])
    index = np.resize(cycle, n_frames)
    dt = 1.0 / trc.rate
    return Trc(
        trc.names,
        trc.points[index],
        np.arange(n_frames) * dt,
        np.arange(1, n_frames + 1),
        trc.rate,
        trc.units,
    )


def load() -> str:
    return f"load {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--take", default=None, help="an image take with truth.trc (default: synthesise one)")
    p.add_argument("--frames", type=int, default=700)
    p.add_argument("--chunk", type=int, default=175)
    p.add_argument("--overlap", type=int, default=10)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--out", default="/tmp/bench_chunks")
    args = p.parse_args()
    out = Path(args.out)
    shutil.rmtree(out / "seq", ignore_errors=True)
    shutil.rmtree(out / "chunked", ignore_errors=True)
    take = Path(args.take) if args.take else out / "take"
    if not args.take:
        clip = back_and_forth(read_trc(shipped_clip("walk")), args.frames)
        synthesise_take(clip, take, cameras=4, size=(320, 240))
    truth = read_trc(take / "truth.trc")
    print(f"# bench_chunks: {take}, {truth.n_frames} frames, chunks of {args.chunk} + {args.overlap} overlap")
    print(
        f"# {platform.node()} {platform.processor() or platform.machine()}, python {platform.python_version()}"
    )
    print(f"# before sequential: {load()}")
    t0 = time.perf_counter()
    track_take(take, out / "seq", init_trc=take / "truth.trc")
    wall_seq = time.perf_counter() - t0
    print(f"# before chunked: {load()}")
    t0 = time.perf_counter()
    client, cluster = connect(n_workers=args.workers)
    try:
        n_workers = len(client.scheduler_info()["workers"])
        _, seams = track_chunked(take, out / "chunked", args.chunk, overlap=args.overlap,
                                 init_trc=take / "truth.trc", client=client)  # fmt: skip
    finally:
        client.close()
        cluster.close()
    wall_chunked = time.perf_counter() - t0
    print(f"# after: {load()}")
    seq, chunked = read_results(out / "seq"), read_results(out / "chunked")
    e_seq, e_chunked = evaluate_run(seq, truth), evaluate_run(chunked, truth)
    apart = 1e3 * np.linalg.norm(chunked.keypoints - seq.keypoints, axis=2).mean(axis=1)
    print(f"{'run':<34} {'wall s':>8} {'speed-up':>9} {'MPJPE mm':>9} {'lost':>5} {'flagged':>8}")
    print(f"{'sequential':<34} {wall_seq:8.1f} {1.0:8.2f}x {e_seq.mpjpe_mm:9.2f} {e_seq.lost_frames:5d} "
          f"{e_seq.flagged_frames:8d}")  # fmt: skip
    print(f"{f'chunked, {n_workers} workers':<34} {wall_chunked:8.1f} {wall_seq / wall_chunked:8.2f}x "
          f"{e_chunked.mpjpe_mm:9.2f} {e_chunked.lost_frames:5d} {e_chunked.flagged_frames:8d}")  # fmt: skip
    print(f"MPJPE difference (chunked - sequential): {e_chunked.mpjpe_mm - e_seq.mpjpe_mm:+.2f} mm")
    print(f"distance between the runs' keypoints per frame: mean {apart.mean():.2f} mm, "
          f"median {np.median(apart):.2f} mm, max {apart.max():.2f} mm (frame {int(apart.argmax())}), "
          f"frames identical: {int(np.sum(apart == 0))}")  # fmt: skip
    for s in seams:
        print(f"seam {s.index}->{s.index + 1} at frame {s.frame}: mean {s.mean_mm:.2f} mm, "
              f"worst {s.worst_mm:.2f} mm ({s.worst_keypoint})")  # fmt: skip


if __name__ == "__main__":
    main()
