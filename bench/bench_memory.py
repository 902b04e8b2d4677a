"""Benchmark: peak memory of ``tracker track`` against the take's length (issue 31).

Target: the peak resident memory of the command on a 2,000-frame synthetic take is at most 1.2x
that on a 200-frame one; a frame loop that streams its results keeps memory flat however long
the take.

- **takes**: a shipped clip (``--clip``, default walk) looped in place
  (``tracker.synth.clip.loop_clip``) to each length of ``--frames`` (default 200 2000), rendered
  by ``tracker.synth.clip.synthesise_take`` with small images (``--cameras`` 4, ``--size``
  320x240, masks/ written, sensor noise 3) so that the render and the run are quick (the
  2,000-frame take: about 6 minutes, 1 GB). They are kept under ``--root``
  (/work/scratch/mem/takes) and, with ``--reuse``, reused when rendered with the same settings.
- **the command**: ``python -m tracker.cli track TAKE --out DIR --force --quiet --init
  TAKE/truth.trc`` (plus ``--cli-args``; the shape calibration runs by default) as the child of
  a fresh wrapper process, which reports ``resource.getrusage(RUSAGE_CHILDREN).ru_maxrss``: the
  peak RSS of the command alone. The wrapper also samples the child's VmRSS every 0.25 s with the
  frames written to q.csv by then: the frame loop's own RSS, from a tenth of the frames in to the
  last frame, tells growth in the loop from a peak set at start-up (imports, kernels, the shape
  calibration). ``--repeats`` rounds, the lengths interleaved, medians; wall time and fps too (the
  machine is shared: memory is the robust figure, not the times).
- **what grows** (``--profile``, or by default when the ratio is above the target): one
  in-process run of ``tracker.pipeline.track_take.track_take`` (the command's options, parsed by
  its own parser) on the longest take (``--profile-frames`` of it) with ``tracemalloc`` snapshots
  every ``--every`` frames, taken from its ``progress`` callback: the process's RSS at each, the
  traced (Python and NumPy) bytes per frame, and the allocation sites whose live bytes grow from
  the first snapshot to the last, as file:line and bytes per frame (``--depth`` > 1: with the
  tracker's call stacks of the three largest, slower).

    python bench/bench_memory.py [--frames 200 2000] [--repeats 3] [--reuse] [--cameras 4]
        [--size 320x240] [--clip walk] [--cli-args="--no-calibrate ..."] [--profile | --no-profile]
        [--profile-frames N] [--every 100] [--top 15] [--depth 1]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path("/work/scratch/mem/takes")
TARGET = 1.2

#: run as ``python -c WRAPPER QCSV ARGS...``: runs ARGS as a child and prints, as JSON on the last
#: line of stderr, its peak RSS (``ru_maxrss``, KiB on Linux), its wall time and samples of its RSS
#: (/proc VmRSS, KiB) every 0.25 s with the rows of QCSV written by then (the frames tracked)
WRAPPER = """
import json, resource, subprocess, sys, tempfile, time
from pathlib import Path
qcsv, t0, samples, log = Path(sys.argv[1]), time.perf_counter(), [], tempfile.TemporaryFile("w+")
proc = subprocess.Popen(sys.argv[2:], stdout=subprocess.DEVNULL, stderr=log, text=True)
status = Path(f"/proc/{proc.pid}/status")
while proc.poll() is None:
    try:
        rss = next(int(l.split()[1]) for l in status.read_text().splitlines() if l.startswith("VmRSS:"))
        rows = qcsv.read_bytes().count(b"\\n") - 1 if qcsv.is_file() else -1
    except (OSError, StopIteration):
        break
    samples.append((rows, rss))
    time.sleep(0.25)
proc.wait()
wall = time.perf_counter() - t0
log.seek(0)
err = log.read()
sys.stderr.write(err[-4000:])
peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
got = {"rc": proc.returncode, "maxrss_kib": peak, "wall": wall, "samples": samples}
sys.stderr.write("\\n" + json.dumps(got) + "\\n")
"""


def take_settings(clip: str, frames: int, cameras: int, size: tuple[int, int]) -> dict:
    return {"clip": clip, "frames": frames, "cameras": cameras, "size": list(size)}


def make_take(root: Path, clip: str, frames: int, cameras: int, size: tuple[int, int], reuse: bool) -> Path:
    """The synthetic take of ``frames`` frames: the clip looped in place, rendered (or, with
    ``reuse``, the one rendered before with the same settings)."""
    from tracker.io.trc import read_trc
    from tracker.synth.clip import shipped_clip, synthesise_take

    take = root / f"{clip}_{cameras}x{size[0]}x{size[1]}_{frames}"
    want = take_settings(clip, frames, cameras, size)
    stamp = take / "bench_memory.json"
    if reuse and (take / "take.json").is_file() and stamp.is_file() and json.loads(stamp.read_text()) == want:
        return take
    stamp.unlink(missing_ok=True)  # written again once the take is complete
    path = shipped_clip(clip)
    n = read_trc(path).n_frames
    loops = 1 + math.ceil(max(frames - n, 0) / max(n - 1, 1))
    print(f"rendering {take} ({frames} frames, {loops} loops of {clip}) ...", flush=True)
    t0 = time.perf_counter()
    info = synthesise_take(path, take, cameras=cameras, size=size, frames=frames, loop=loops)
    if info["frames"] != frames:
        raise SystemExit(f"{take}: rendered {info['frames']} frames, wanted {frames}")
    stamp.write_text(json.dumps(want) + "\n")
    print(
        f"rendered {take.name} in {time.perf_counter() - t0:.0f} s",
        flush=True,
    )
    return take


def peak_rss(take: Path, extra: list[str]) -> dict:
    """One ``tracker track`` of the whole take in a fresh wrapper process: its peak RSS (MB), wall
    time (s, the process from start to end), steady fps (summary.json's, the frame loop's), and
    the RSS of the frame loop (MB) at its first and last sampled frames, with those frames."""
    with tempfile.TemporaryDirectory(dir=take.parent) as tmp:
        out = Path(tmp) / "result"
        cmd = [sys.executable, "-m", "tracker.cli", "track", str(take), "--out", str(out), "--force", "--quiet",
               "--init", str(take / "truth.trc"), *extra]  # fmt: skip
        proc = subprocess.run(
            [sys.executable, "-c", WRAPPER, str(out / "q.csv"), *cmd], capture_output=True, text=True
        )
        lines = proc.stderr.strip().splitlines()
        got = json.loads(lines[-1]) if lines and lines[-1].startswith("{") else {"rc": proc.returncode}
        if proc.returncode != 0 or got["rc"] != 0:
            raise SystemExit(f"tracker track failed ({got['rc']}):\n{proc.stderr[-3000:]}")
        summary = json.loads((out / "summary.json").read_text())
    # the frame loop's samples, from a tenth of the frames in (past its first frames' one-off
    # allocations) up to the first with every frame written (then the process ends)
    last = max((rows for rows, _ in got["samples"]), default=0)
    loop = [(rows, kib / 1024.0) for rows, kib in got["samples"] if rows >= max(1, last // 10)]
    if loop:
        loop = loop[: 1 + next(k for k, (rows, _) in enumerate(loop) if rows == last)]
    return {
        "mb": got["maxrss_kib"] / 1024.0,  # ru_maxrss is in KiB on Linux
        "wall": got["wall"],
        "frames": int(summary["frames"]),
        "steady_fps": float(summary["fps"]),
        "loop_first": loop[0] if loop else (0, float("nan")),  # (frames written, RSS MB)
        "loop_last": loop[-1] if loop else (0, float("nan")),
        "loop_max": max((mb for _, mb in loop), default=float("nan")),
    }


def _rss_mb() -> float:
    """This process's resident set now, MB (Linux /proc)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def profile(take: Path, extra: list[str], every: int, top: int, frames: int | None, depth: int) -> None:
    """What grows with the frames: ``track_take`` in this process with a ``tracemalloc`` snapshot
    every ``every`` frames; prints the allocation sites (file:line) whose live memory grows from
    the first snapshot to the last, in bytes per frame, with the RSS at each snapshot."""
    import tracemalloc

    from tracker.cli.commands import _run_options
    from tracker.cli.parser import build_parser
    from tracker.pipeline.track_take import track_take

    with tempfile.TemporaryDirectory(dir=take.parent) as tmp:
        out = Path(tmp) / "result"
        init = take / "truth.trc"
        argv = ["track", str(take), "--out", str(out), "--force", "--quiet", "--init", str(init), *extra]
        args = build_parser().parse_args(argv)
        options = _run_options(args)  # the command's own settings for these options
        points: list[tuple[int, float, int, int]] = []  # frame, RSS MB, traced, tracemalloc's own
        kept: dict[str, tuple[int, tracemalloc.Snapshot]] = {}  # the first and the last snapshot only

        def progress(outcome, total: int) -> None:
            done = outcome.frame + 1
            if done % every == 0:
                kept.pop("last", None)  # freed before the next is taken: held snapshots do not grow
                snap = tracemalloc.take_snapshot()  # unfiltered: filter_traces is slow on many traces
                kept["last" if "first" in kept else "first"] = (done, snap)
                points.append(
                    (
                        done,
                        _rss_mb(),
                        tracemalloc.get_traced_memory()[0],
                        tracemalloc.get_tracemalloc_memory(),
                    )
                )
                print(f"  frame {done}: RSS {points[-1][1]:.1f} MB (tracemalloc's own {points[-1][3] / 2**20:.1f}), "
                      f"traced {points[-1][2] / 2**20:.1f} MB", flush=True)  # fmt: skip

        print(f"\nprofile: track_take in this process on {take.name} ({frames or 'all'} frames), "
              f"tracemalloc snapshot every {every} frames", flush=True)  # fmt: skip
        tracemalloc.start(depth)
        t0 = time.perf_counter()
        try:
            track_take(
                take, out, init_trc=init, options=options, frames=frames, force=True, progress=progress
            )
        finally:
            tracemalloc.stop()
        print(f"  ({time.perf_counter() - t0:.0f} s with tracemalloc on)")
    if "last" not in kept:
        print("profile: fewer than two snapshots; lower --every")
        return
    (f0, s0), (f1, s1) = kept["first"], kept["last"]
    span = f1 - f0
    xs = np.array([p[0] for p in points], float)
    rss = np.array([p[1] * 2**20 - p[3] for p in points])  # less tracemalloc's own memory
    traced = np.array([p[2] for p in points], float)
    half = len(xs) // 2  # the second half: the steady growth, past one-off compiles and caches

    def slope(y: np.ndarray, lo: int = 0) -> float:
        return float(np.polyfit(xs[lo:], y[lo:], 1)[0]) if len(xs) - lo >= 2 else float("nan")

    print(f"\ngrowth from frame {f0} to {f1} (least squares over the snapshots; over their second half):\n"
          f"  RSS less tracemalloc's own {rss[0] / 2**20:.1f} -> {rss[-1] / 2**20:.1f} MB, "
          f"{slope(rss):.0f} bytes/frame ({slope(rss, half):.0f})\n"
          f"  traced (Python and NumPy) {traced[0] / 2**20:.1f} -> {traced[-1] / 2**20:.1f} MB, "
          f"{slope(traced):.0f} bytes/frame ({slope(traced, half):.0f})")  # fmt: skip
    grown = [d for d in s1.compare_to(s0, "lineno") if d.size_diff > 0 and not _own(d.traceback, progress)]
    grown.sort(key=lambda d: d.size_diff, reverse=True)
    print(f"\ntop {top} allocation sites by growth (live bytes at frame {f1} minus frame {f0}):")
    print("| site (file:line, innermost frame) | bytes/frame | blocks/frame | live at end, KB |")
    print("|---|---|---|---|")
    for d in grown[:top]:
        fr = d.traceback[-1]
        print(f"| {_short(fr.filename)}:{fr.lineno} | {d.size_diff / span:.0f} | {d.count_diff / span:.2f} | "
              f"{d.size / 1024:.0f} |")  # fmt: skip
    if depth < 2:
        return
    by_tb = [d for d in s1.compare_to(s0, "traceback") if d.size_diff > 0 and not _own(d.traceback, progress)]
    by_tb.sort(key=lambda d: d.size_diff, reverse=True)
    print("\nwhere the three largest come from (call stacks, innermost last, the tracker's frames):")
    for d in by_tb[:3]:
        print(f"- {d.size_diff / span:.0f} bytes/frame:")
        for fr in d.traceback:  # a Traceback iterates outermost first
            if "tracker" in fr.filename or "bench" in fr.filename:
                print(f"    {_short(fr.filename)}:{fr.lineno}")


def _own(traceback, callback) -> bool:
    """An allocation of the profiler itself (the snapshots, the records ``callback`` keeps, the
    imports), not of the run."""
    code = callback.__code__
    lines = range(code.co_firstlineno, max(line for *_, line in code.co_lines() if line) + 1)
    inner = traceback[-1].filename
    return (
        inner.endswith("tracemalloc.py")
        or inner.startswith("<frozen importlib")
        or any(f.filename == code.co_filename and f.lineno in lines for f in traceback)
    )


def _short(filename: str) -> str:
    """A path from its package on (``tracker/io/results.py``), else its last two parts."""
    parts = Path(filename).parts
    for anchor in ("tracker", "bench", "site-packages"):
        if anchor in parts:
            i = len(parts) - 1 - parts[::-1].index(anchor)
            return "/".join(parts[i + (anchor == "site-packages") :])
    return "/".join(parts[-2:])


def _git_state() -> str:
    repo = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=repo, capture_output=True, text=True
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "tracker"], cwd=repo, capture_output=True, text=True
        )
    except OSError:
        return "unknown"
    n = len(dirty.stdout.splitlines())
    return head.stdout.strip() + (f" + {n} uncommitted files under tracker/" if n else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--frames", type=int, nargs="+", default=[200, 2000], help="take lengths (default 200 2000)"
    )
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--clip", default="walk", help="shipped clip to loop (walk, kick) or a TRC path")
    ap.add_argument("--cameras", type=int, default=4)
    ap.add_argument("--size", default="320x240", help="image size WxH (default 320x240)")
    ap.add_argument("--root", type=Path, default=ROOT, help=f"where the takes are kept (default {ROOT})")
    ap.add_argument("--reuse", action="store_true", help="reuse takes rendered before with the same settings")
    ap.add_argument(
        "--cli-args",
        default="",
        help='more tracker track options, one string: --cli-args="--no-calibrate ..."',
    )
    prof = ap.add_mutually_exclusive_group()
    prof.add_argument("--profile", action="store_true", help="profile what grows even when the ratio is met")
    prof.add_argument("--no-profile", action="store_true", help="never profile")
    ap.add_argument(
        "--profile-frames", type=int, default=None, help="frames of the profiled run (default all)"
    )
    ap.add_argument("--every", type=int, default=100, help="frames between two tracemalloc snapshots")
    ap.add_argument("--top", type=int, default=15, help="allocation sites listed")
    ap.add_argument(
        "--depth", type=int, default=1, help="frames of the call stack tracemalloc keeps (slower)"
    )
    args = ap.parse_args()
    width, height = (int(v) for v in args.size.lower().split("x"))
    extra = shlex.split(args.cli_args)
    lengths = sorted(set(args.frames))
    takes = {
        n: make_take(args.root, args.clip, n, args.cameras, (width, height), args.reuse) for n in lengths
    }
    print(f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}, load {' '.join(f'{v:.1f}' for v in os.getloadavg())}; tracker {_git_state()}")  # fmt: skip
    print(f"takes: {args.clip} looped, {args.cameras} cameras {width}x{height}, masks, noise 3; tracker track "
          f"--init TAKE/truth.trc --force --quiet {' '.join(extra) or '(defaults: shape calibration on)'}; "
          f"peak RSS = ru_maxrss of the command's process; {args.repeats} rounds, interleaved, medians")  # fmt: skip
    runs: dict[int, list[dict]] = {n: [] for n in lengths}
    for r in range(args.repeats):
        for n in lengths:
            runs[n].append(peak_rss(takes[n], extra))
            c = runs[n][-1]
            print(f"round {r + 1}, {n} frames: peak RSS {c['mb']:.1f} MB (frame loop: {c['loop_first'][1]:.1f} MB "
                  f"at frame {c['loop_first'][0]}, {c['loop_last'][1]:.1f} at {c['loop_last'][0]}, max "
                  f"{c['loop_max']:.1f}), {c['wall']:.1f} s, steady {c['steady_fps']:.1f} fps, "
                  f"load {os.getloadavg()[0]:.1f}", flush=True)  # fmt: skip
    keys = ("mb", "wall", "steady_fps", "loop_max")
    med = {n: {k: float(np.median([c[k] for c in runs[n]])) for k in keys} for n in lengths}
    for n in lengths:
        for k in ("loop_first", "loop_last"):
            med[n][k] = float(np.median([c[k][1] for c in runs[n]]))
            med[n][k + "_frame"] = int(np.median([c[k][0] for c in runs[n]]))
    print()
    print("| frames | peak RSS, MB (median) | min - max | frame loop: RSS from a tenth of the frames to the last, MB | "
          "frame loop max, MB | wall, s | fps, whole process | fps, steady |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for n in lengths:
        mbs = [c["mb"] for c in runs[n]]
        m = med[n]
        print(f"| {n} | {m['mb']:.1f} | {min(mbs):.1f} - {max(mbs):.1f} | {m['loop_first']:.1f} (frame "
              f"{m['loop_first_frame']}) -> {m['loop_last']:.1f} (frame {m['loop_last_frame']}) | "
              f"{m['loop_max']:.1f} | {m['wall']:.1f} | {n / m['wall']:.2f} | {m['steady_fps']:.2f} |")  # fmt: skip
    short, long = lengths[0], lengths[-1]
    ratio = med[long]["mb"] / med[short]["mb"]
    slope = (med[long]["mb"] - med[short]["mb"]) * 2**20 / (long - short) if long > short else 0.0
    verdict = "meets" if ratio <= TARGET else "misses"
    m = med[long]
    growth = (m["loop_last"] - m["loop_first"]) * 2**20 / max(m["loop_last_frame"] - m["loop_first_frame"], 1)
    print(f"\npeak RSS {long} / {short} frames: {ratio:.3f} ({verdict} the target <= {TARGET}); "
          f"{slope:.0f} bytes per frame of the take between the two peaks; the frame loop of the "
          f"{long}-frame take grows {growth:.0f} bytes/frame (RSS at its first and last sampled frames)")  # fmt: skip
    if not args.no_profile and (args.profile or ratio > TARGET):
        profile(takes[long], extra, args.every, args.top, args.profile_frames, args.depth)


if __name__ == "__main__":
    main()
