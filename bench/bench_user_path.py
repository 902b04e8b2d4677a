"""Benchmark: the user's path. ``tracker track`` as a process against its decode floor.

What a user waits for is the whole command, not the fit. For one take, in one run, interleaved
(``--repeats`` rounds of each, medians):

- **decode floor**: the take's frames decoded and nothing else. PNGs are read with
  ``cv2.imread``, videos with one ``cv2.VideoCapture`` per camera read in frame order, the
  cameras of a frame on a pool of ``--threads`` threads (the evidence workers the tracker may
  use).
- **in memory** (PNG takes with masks or background frames): the tracker on frames decoded
  beforehand, with the evidence the command would build (``tracker.evidence.builder``, the
  look-ahead thread); nothing decoded inside the timing.
- **the command**: ``python -m tracker.cli track TAKE --out DIR --force --quiet`` (plus
  ``--init``), as a user runs it. Its wall time, its steady fps (summary.json's, the frame
  loop's), and the rest, start-up (imports, kernels, model, start, calibration), as wall time
  minus frames / steady fps.
- **imports**: ``python -c "import tracker.cli, tracker.pipeline.track_take"``, the part of the
  start-up no take changes; the calibration's share is run.json's ``seconds_total``.
- **the baseline** (``--baseline DIR``, a checkout of another version, e.g. ``git worktree add
  DIR <commit>``): the same command run from that code (``PYTHONPATH=DIR``), interleaved with
  this one, and the ratio of the two.

Ratios to the floor are measured in the same run; they are the robust figures on a shared
machine.

    python bench/bench_user_path.py TAKE [--init TRC] [--frames N] [--repeats 3] [--threads 2]
        [--cli-args "--no-calibrate ..."] [--baseline DIR]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import resource
import shlex
import subprocess
import sys
import tempfile
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np

from tracker.body import Body
from tracker.evidence.builder import EvidenceBuilder
from tracker.evidence.lookahead import EvidenceAhead, ahead_evidence_fn
from tracker.ik import initial_pose_from_trc
from tracker.io.take import open_take
from tracker.pipeline.options import RunOptions, silhouette_source
from tracker.track.segmenter_loop import tracker_options_for
from tracker.track.tracker import Tracker

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv")


def _png_paths(take: Path, frames: int) -> list[list[Path]]:
    """Per frame, the PNG of every camera (``images/<camera>/*.png``, sorted)."""
    cams = sorted(p for p in (take / "images").iterdir() if p.is_dir())
    per_cam = [sorted(c.glob("*.png"))[:frames] for c in cams]
    n = min(len(p) for p in per_cam)
    return [[p[i] for p in per_cam] for i in range(n)]


def decode_floor(take: Path, frames: int, threads: int) -> tuple[float, int]:
    """(seconds, frames) to decode the take's first ``frames`` frames, every camera of a frame
    on a pool of ``threads``."""
    videos = sorted(p for p in (take / "videos").iterdir() if p.suffix.lower() in VIDEO_SUFFIXES) \
        if (take / "videos").is_dir() else []  # fmt: skip
    with ThreadPoolExecutor(threads) as pool:
        if videos:
            caps = [cv2.VideoCapture(str(v)) for v in videos]
            t0 = time.perf_counter()
            n = 0
            for _ in range(frames):
                got = list(pool.map(lambda c: c.read()[0], caps))
                if not all(got):
                    break
                n += 1
            wall = time.perf_counter() - t0
            for c in caps:
                c.release()
            return wall, n
        paths = _png_paths(take, frames)
        t0 = time.perf_counter()
        for row in paths:
            list(pool.map(lambda p: cv2.imread(str(p), cv2.IMREAD_COLOR), row))
        return time.perf_counter() - t0, len(paths)


def in_memory(take: Path, init: Path, frames: int, threads: int) -> tuple[float, int] | None:
    """(seconds, frames) of the tracker on frames decoded beforehand, with the command's
    silhouette source; None for a take whose source is the segmenter."""
    options = RunOptions(workers=threads)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        opened = open_take(take, 1.0)
    tf = opened.frames
    source = silhouette_source(tf, options.silhouettes, (take / "videos").is_dir(), options.use_masks)
    if source not in ("masks", "background"):
        opened.close()
        return None
    n = min(frames, len(tf))
    images = [tf.read(i) for i in range(n)]
    masks = [tf.read_available(i, masks=True).masks for i in range(n)] if source == "masks" else None
    builder = EvidenceBuilder.from_take(tf, options.evidence, workers=threads, use_masks=source == "masks")
    body, q0 = initial_pose_from_trc(Body.from_urdf(), init)
    tracker = Tracker(body, opened.rig, q0, tracker_options_for(options.tracker, source))
    ahead = EvidenceAhead(builder, threaded=True)
    evidence_fn = ahead_evidence_fn(tracker, ahead, lambda i: (images[i], masks[i] if masks else None), n)
    t0 = time.perf_counter()
    tracker.run(range(n), evidence_fn)
    wall = time.perf_counter() - t0
    ahead.close()
    builder.close()
    opened.close()
    return wall, n


def command(take: Path, init: Path | None, frames: int, extra: list[str], code: Path | None = None) -> dict:
    """Wall time, frames and steady fps of ``tracker track`` as a process (of the tracker in
    folder ``code`` when given: ``PYTHONPATH=code``)."""
    env = dict(os.environ, PYTHONPATH=str(code)) if code is not None else None
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "result"
        args = [sys.executable, "-m", "tracker.cli", "track", str(take), "--out", str(out), "--force", "--quiet",
                "--frames", str(frames), *(["--init", str(init)] if init else []), *extra]  # fmt: skip
        t0, cpu0 = time.perf_counter(), _children_cpu()
        proc = subprocess.run(args, capture_output=True, text=True, env=env, cwd=tmp)
        wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
        if proc.returncode != 0:
            raise SystemExit(f"tracker track failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
        summary = json.loads((out / "summary.json").read_text())
        run = json.loads((out / "run.json").read_text())
        with open(out / "frames.csv", newline="") as f:
            row0 = next(csv.DictReader(f))
        first_ms = float(row0["evidence_ms"]) + float(row0["fit_ms"])
    n, fps = int(summary["frames"]), float(summary["fps"])
    calibration = float((run.get("calibration") or {}).get("seconds_total", 0.0))
    return {
        "wall": wall,
        "frames": n,
        "steady_fps": fps,
        "startup": wall - n / fps,
        "calibration": calibration,
        "cpu": cpu,
        "first_ms": first_ms,
    }


def _children_cpu() -> float:
    """CPU seconds (user + system) of the finished child processes so far."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def imports() -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import tracker.cli, tracker.pipeline.track_take"], check=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("take", type=Path)
    ap.add_argument(
        "--init", type=Path, default=None, help="start TRC (default: the take's truth.trc if any)"
    )
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--threads", type=int, default=2, help="decode threads of the floor, evidence workers in memory"
    )
    ap.add_argument("--cli-args", default="", help="more tracker track options, one string")
    ap.add_argument(
        "--baseline", type=Path, default=None, help="a checkout of another version to compare with"
    )
    ap.add_argument("--baseline-args", default=None, help="its tracker track options (default: --cli-args)")
    args = ap.parse_args()
    args.take = args.take.resolve()  # the commands run in a folder of their own
    init = args.init or (args.take / "truth.trc" if (args.take / "truth.trc").is_file() else None)
    init = init.resolve() if init is not None else None
    extra = shlex.split(args.cli_args)
    print(f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"load {os.getloadavg()[0]:.1f}")  # fmt: skip
    print(f"take: {args.take}, {args.frames} frames, init: {init or 'automatic start'}, threads {args.threads}, "
          f"repeats {args.repeats} (interleaved), tracker track {' '.join(extra) or '(defaults)'}")  # fmt: skip
    floor, memory, cli, imp, base = [], [], [], [], []
    base_extra = shlex.split(args.baseline_args) if args.baseline_args is not None else extra
    for r in range(args.repeats):
        s, n = decode_floor(args.take, args.frames, args.threads)
        floor.append(n / s)
        m = in_memory(args.take, init, args.frames, args.threads) if init else None
        if m is not None:
            memory.append(m[1] / m[0])
        c = command(args.take, init, args.frames, extra)
        cli.append(c)
        if args.baseline is not None:
            base.append(command(args.take, init, args.frames, base_extra, args.baseline))
            b = base[-1]
            print(f"  baseline: {b['frames'] / b['wall']:.2f} fps ({b['wall']:.1f} s, steady {b['steady_fps']:.1f} fps, "
                  f"start-up {b['startup']:.1f} s, {b['cpu']:.1f} CPU s)", flush=True)  # fmt: skip
        imp.append(imports())
        print(f"round {r + 1}: floor {floor[-1]:.1f} fps, in memory {memory[-1] if m else float('nan'):.1f} fps, "
              f"command {c['frames'] / c['wall']:.2f} fps ({c['wall']:.1f} s, steady {c['steady_fps']:.1f} fps, "
              f"start-up {c['startup']:.1f} s, {c['cpu']:.1f} CPU s), imports {imp[-1]:.1f} s", flush=True)  # fmt: skip
    med = float(np.median(floor))
    whole = float(np.median([c["frames"] / c["wall"] for c in cli]))
    steady = float(np.median([c["steady_fps"] for c in cli]))
    mem = float(np.median(memory)) if memory else float("nan")
    print()
    print("| path | fps (median) | / decode floor |")
    print("|---|---|---|")
    print(f"| decode floor ({args.threads} threads) | {med:.1f} | 1.00 |")
    print(f"| tracker in memory | {mem:.1f} | {mem / med:.2f} |")
    print(f"| tracker track, steady (frame loop) | {steady:.1f} | {steady / med:.2f} |")
    print(f"| tracker track, whole process | {whole:.2f} | {whole / med:.2f} |")
    if base:
        b_whole = float(np.median([b["frames"] / b["wall"] for b in base]))
        b_steady = float(np.median([b["steady_fps"] for b in base]))
        print(f"| baseline ({args.baseline}), steady | {b_steady:.1f} | {b_steady / med:.2f} |")
        print(f"| baseline ({args.baseline}), whole process | {b_whole:.2f} | {b_whole / med:.2f} |")
        print()
        b_cpu = float(np.median([b["cpu"] for b in base]))
        print(f"CPU seconds of the whole command (the load-robust figure): {np.median([c['cpu'] for c in cli]):.1f} s, "
              f"baseline {b_cpu:.1f} s")  # fmt: skip
        print(f"this code against the baseline: steady {steady / b_steady:.2f}x, whole process {whole / b_whole:.2f}x; "
              f"baseline start-up {np.median([b['startup'] for b in base]):.1f} s, "
              f"calibration {np.median([b['calibration'] for b in base]):.1f} s")  # fmt: skip
    print()
    print(f"start-up of the command (wall - frames / steady fps): {np.median([c['startup'] for c in cli]):.1f} s, "
          f"of which imports {np.median(imp):.1f} s and the shape calibration "
          f"{np.median([c['calibration'] for c in cli]):.1f} s; whole command {np.median([c['wall'] for c in cli]):.1f} s, "
          f"{np.median([c['cpu'] for c in cli]):.1f} CPU s")  # fmt: skip
    print(f"first frame (its evidence and fit, frames.csv): {np.median([c['first_ms'] for c in cli]):.0f} ms")


if __name__ == "__main__":
    main()
