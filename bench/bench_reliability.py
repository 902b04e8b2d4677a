"""Benchmark: the tracker through faults, on the shared clips with corrupted frames, and on a
long take (drift, memory, resume).

1. Fault table (walk, 6 cameras 640x480, masks): each fault injected into a copy of the take;
   what the tracker did (flags), frames lost (per-frame MPJPE over the threshold against
   truth.trc), and the error after recovery (mean and max MPJPE over the frames after the
   fault ends). The baseline is the same take undamaged, in the same run.
2. Shared clips with 10% of one camera's frames corrupted (black, noise, deleted), on
   background-subtracted silhouettes (the images alone, as with a real camera): fraction of
   frames tracked (per-frame MPJPE < threshold), against the same clip undamaged, and against
   the loop without this issue's additions (no continued fits, no divergence checks or
   recovery) measured in the same run.
3. Long takes: walk and dance_a played forward then backward (an in-place loop: the subject
   stays in the capture volume; a plain loop of these clips walks out of it) to 700 frames,
   with eased turns (a cosine time warp: no faster than the clip, stopping at each turn); MPJPE of the first and last 100 frames, RSS of the process
   every 100 frames, and a run interrupted at frame 350 then resumed, compared with the
   unbroken run.

    python bench/bench_reliability.py [--work DIR] [--size 640x480] [--long-frames 700]
        [--clips walk run kick punch dance_a] [--long-clips walk dance_a] [--skip-long] [--threshold-mm 30]
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import time
import warnings
from pathlib import Path

import cv2
import numpy as np

from tracker.body import Body
from tracker.camera import Camera
from tracker.camera.rig import Rig
from tracker.evidence import EvidenceBuilder
from tracker.io.qcsv import read_q_csv
from tracker.io.results import FAILURE_FLAGS, read_results
from tracker.io.take import open_take
from tracker.io.trc import Trc, read_trc
from tracker.pipeline.evaluation import evaluate_run
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import track_take
from tracker.synth.clip import synthesise_take
from tracker.track.tracker import FrameRecord, Tracker, TrackerOptions, capture_counts

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "motions"
LOCAL = Path(__file__).resolve().parents[1] / "tracker" / "data"
#: The loop as it was before the reliability work: no continued fits, no checks but the jump.
PLAIN = TrackerOptions(extra_iter=0, recover=False, volume_views=0, limit_jump=0, unexplained_max=0)


def clip_path(name: str) -> Path:
    for folder in (SHARED, LOCAL):
        if (folder / f"{name}.trc").is_file():
            return folder / f"{name}.trc"
    raise SystemExit(f"clip {name!r} not found in {SHARED} or {LOCAL}")


def rss_mb() -> float:
    """Current resident set size of this process, MB (Linux /proc; 0 elsewhere)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def make_take(work: Path, name: str, motion, size, frames=None) -> Path:
    take = work / "takes" / f"{name}-{size[0]}x{size[1]}"
    if not (take / "truth.trc").is_file():
        synthesise_take(motion, take, cameras=6, size=size, frames=frames, seed=0)
    return take


def palindrome(trc: Trc, frames: int, eased: bool = True) -> Trc:
    """The clip played forward then backward, repeated to ``frames`` frames: it stays in place.

    ``eased``: with a cosine time warp, clip position ``(L - 1) (1 - cos(pi t / T)) / 2`` with
    ``T = (L - 1) pi / 2`` frames, so that the motion slows to a stop at each turn and is
    nowhere faster than the original (keypoints interpolated linearly between frames);
    otherwise the direction flips within one frame (a velocity jump no real motion has).
    """
    L = len(trc.points)
    if eased:
        T = (L - 1) * np.pi / 2
        phase = (L - 1) * (1 - np.cos(np.pi * np.arange(frames) / T)) / 2
        i0 = np.clip(np.floor(phase).astype(int), 0, L - 2)
        w = (phase - i0)[:, None, None]
        points = (1 - w) * trc.points[i0] + w * trc.points[i0 + 1]
    else:
        cycle = np.concatenate([trc.points, trc.points[-2:0:-1]])
        points = np.concatenate([cycle] * -(-frames // len(cycle)))[:frames]
    n = len(points)
    return Trc(trc.names, points, np.arange(n) / trc.rate, np.arange(1, n + 1), trc.rate, trc.units)


# --- faults -----------------------------------------------------------------------------------


def damage(src: Path, dst: Path, kind: str, frames, camera: str = "cam2", seed: int = 0) -> Path:
    """A copy of take ``src`` with ``frames`` of ``camera`` damaged (``camera`` "all": every one)."""
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(src, dst)
    rng = np.random.default_rng(seed)
    cams = [c.name for c in Rig.load(dst / "calibration.toml").cameras] if camera == "all" else [camera]
    for cam in cams:
        for f in frames:
            image = dst / "images" / cam / f"{f:06d}.png"
            mask = dst / "masks" / cam / f"{f:06d}.png"
            shape = cv2.imread(str(image)).shape
            if kind == "deleted":
                image.unlink()
                mask.unlink(missing_ok=True)
            elif kind == "corrupt":
                image.write_bytes(rng.integers(0, 256, 2000, dtype=np.uint8).tobytes())
            elif kind == "truncated":
                data = image.read_bytes()
                image.write_bytes(data[: len(data) // 3])
            elif kind == "black":
                cv2.imwrite(str(image), rng.integers(0, 3, shape).astype(np.uint8))
                if mask.exists():
                    cv2.imwrite(str(mask), np.zeros(shape[:2], np.uint8))
            elif kind == "noise":
                cv2.imwrite(str(image), rng.integers(0, 256, shape).astype(np.uint8))
                if mask.exists():  # a segmenter fed noise returns noise
                    cv2.imwrite(str(mask), (rng.random(shape[:2]) < 0.5).astype(np.uint8) * 255)
            elif kind == "empty_view":  # the person leaves this view: the image has nobody
                cv2.imwrite(str(mask), np.zeros(shape[:2], np.uint8))
                background = sorted((dst / "background" / cam).glob("*.png"))
                if background:
                    shutil.copy(background[0], image)
            elif kind == "wrong_size":
                cv2.imwrite(str(image), np.zeros((shape[0] // 2, shape[1] // 2, 3), np.uint8))
            else:
                raise ValueError(kind)
    return dst


def run(take: Path, out: Path, options: RunOptions | None = None) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        summary = track_take(take, out, init_trc=take / "truth.trc", options=options or RunOptions())
        wall = time.perf_counter() - t0
    res = read_results(out)
    err = evaluate_run(res, read_trc(take / "truth.trc")).per_frame_mm
    flags = [set(filter(None, r["flags"].split("|"))) for r in res.diagnostics]
    return dict(summary=summary, err=err, flags=flags, wall=wall)


def describe(flags: list[set[str]]) -> str:
    """What the tracker did: its flags, each with the number of frames that carry it."""
    counts: dict[str, int] = {}
    for f in flags:
        for key in {{"dropped": "dropped view", "empty": "empty view"}.get(k.split(":")[0], k) for k in f}:
            counts[key] = counts.get(key, 0) + 1
    return ", ".join(f"{k} x{v}" for k, v in sorted(counts.items())) or "nothing flagged"


def fault_table(work: Path, size, threshold: float, only_walk_out: bool = False) -> list[str]:
    take = make_take(work, "walk", clip_path("walk"), size)
    n = len(read_trc(take / "truth.trc").points)
    rng = np.random.default_rng(1)
    tenth = sorted(rng.choice(np.arange(1, n), size=max(1, n // 10), replace=False).tolist())
    gap = list(range(15, 20))
    bg = RunOptions(use_masks=False)
    cases = [
        ("none (baseline, masks)", None, None, None, RunOptions()),
        ("none (baseline, background subtraction)", None, None, None, bg),
        ("10% of cam2's frames deleted", "deleted", tenth, "cam2", RunOptions()),
        ("10% of cam2's files corrupt (random bytes)", "corrupt", tenth, "cam2", RunOptions()),
        ("10% of cam2's files truncated", "truncated", tenth, "cam2", RunOptions()),
        ("one cam2 frame of half size", "wrong_size", tenth[:1], "cam2", RunOptions()),
        ("10% of cam2 black (mask empty)", "black", tenth, "cam2", RunOptions()),
        ("10% of cam2 black, background subtraction", "black", tenth, "cam2", bg),
        ("10% of cam2 noise (mask noise)", "noise", tenth, "cam2", RunOptions()),
        ("10% of cam2 noise, background subtraction", "noise", tenth, "cam2", bg),
        ("person leaves cam0 for 5 frames", "empty_view", gap, "cam0", RunOptions()),
        ("every view empty for 5 frames", "empty_view", gap, "all", RunOptions()),
        ("every view black for 5 frames, background subtraction", "black", gap, "all", bg),
    ]
    rows = [
        "| fault | what the tracker did | frames lost | MPJPE after (mean / max, mm) |",
        "|---|---|---|---|",
    ]
    for label, kind, frames, camera, options in [] if only_walk_out else cases:
        src = (
            take
            if kind is None
            else damage(take, work / "faulty" / label.replace(" ", "_"), kind, frames, camera)
        )
        r = run(src, work / "results" / label.replace(" ", "_"), options)
        err = r["err"]
        after = err[(max(frames) + 1) :] if frames else err
        lost = int(np.sum(err > threshold))
        rows.append(
            f"| {label} | {describe(r['flags'])} | {lost} of {n} | {after.mean():.1f} / {after.max():.1f} |"
        )
        print(rows[-1], flush=True)
    if not only_walk_out:
        rows.append(knocked_row(take, threshold))
        print(rows[-1], flush=True)
    rows.append(walk_out_row(work, size, threshold))
    print(rows[-1], flush=True)
    return rows


def knocked_row(take: Path, threshold: float) -> str:
    """The loop knocked off at frame 12 (previous pose 0.5 m away, arms thrown up), with and
    without the recovery."""
    body = Body.from_urdf(take / "truth_body.urdf")
    opened = open_take(take)
    rig, frames = opened.rig, opened.frames
    _, q_true, _ = read_q_csv(take / "truth_q.csv")
    builder = EvidenceBuilder.from_take(frames)

    def evidence(i, boxes):
        return builder.take_frame(frames, i, boxes, skip_unboxed=bool(boxes))

    out = {}
    for recover in (False, True):
        tracker = Tracker(body, rig, q_true[0], TrackerOptions(recover=recover))
        errs, flags, previous = [], [], None
        for i in range(len(q_true)):
            if i == 12:
                knocked = previous.copy()
                knocked[:2] += [0.4, 0.3]
                for name in ("shoulder_r_flexion", "shoulder_l_flexion"):
                    knocked[7 + body.joint_names.index(name)] = 2.5
                tracker.restore(knocked[None], [FrameRecord(flags=("jump",))])
            o = tracker.step(i, evidence)
            previous = o.q
            errs.append(1e3 * np.linalg.norm(o.keypoints - body.keypoints(q_true[i]), axis=1).mean())
            flags.append(set(o.flags))
        out[recover] = (np.array(errs), flags)
    frames.close()
    builder.close()
    err, flags = out[True]
    err0, _ = out[False]
    n = len(err)
    return (
        f"| loop knocked off at frame 12 (pose 0.5 m away, arms up) | {describe(flags)} | "
        f"{int(np.sum(err > threshold))} of {n} (without recovery: {int(np.sum(err0 > threshold))}) | "
        f"{err[12:].mean():.1f} / {err[12:].max():.1f} (without: {err0[12:].mean():.0f} / {err0[12:].max():.0f}) |"
    )


def walk_out_row(work: Path, size, threshold: float) -> str:
    """walk looped 8 times (10 m) from the centre of a ring of radius 4 m: the subject walks
    out of the capture volume."""
    take = work / "takes" / f"walk_out8-{size[0]}x{size[1]}"
    if not (take / "truth.trc").is_file():
        start = np.array([-5.0, 0.0])  # the looped (8 x 1.24 m), centred clip starts here
        cams = []
        for i in range(6):
            a = np.radians(30 + 60 * i)  # no camera on the path (y = 0)
            centre = (start[0] + 4 * np.cos(a), 4 * np.sin(a), 1.2)
            cams.append(Camera.look_at(f"cam{i}", centre, (start[0], 0.0, 0.9), size, 50.0))
        rig_path = work / "walk_out_rig.toml"
        Rig(tuple(cams)).save(rig_path)
        synthesise_take(clip_path("walk"), take, rig_path=rig_path, loop=8, seed=0, carry_root=True)
    r = run(take, work / "results" / "walk_out")
    err, flags = r["err"], r["flags"]
    hip = read_trc(take / "truth.trc").marker("Hip")
    rig = Rig.load(take / "calibration.toml")
    seen = capture_counts(rig, hip) >= min(TrackerOptions().volume_views, len(rig))
    left = int(np.argmin(seen)) if not seen.all() else len(err)
    flagged = [i for i, f in enumerate(flags) if f & set(FAILURE_FLAGS)]
    inside = err[:left]
    return (
        f"| subject walks out of the capture volume (walk x8 from the centre of the ring, {len(err)} frames; "
        f"the pelvis leaves the 3-camera volume at frame {left}) | {describe(flags)}; first failure flag at "
        f"frame {flagged[0] if flagged else None}, frames after leaving flagged: "
        f"{sum(1 for i in flagged if i >= left)} of {len(err) - left} | {int(np.sum(inside > threshold))} of "
        f"{left} before leaving | before leaving: {inside.mean():.1f} / {inside.max():.1f} |"
    )


def _looped(name: str, loops: int) -> Trc:
    from tracker.synth.clip import loop_clip

    return loop_clip(read_trc(clip_path(name)), loops, carry_root=True)


# --- the shared clips with 10% of one camera corrupted ------------------------------------------


def clip_table(work: Path, clips, size, threshold: float) -> list[str]:
    rows = [
        "| clip | frames | plain loop, clean | clean | 10% cam2 black | 10% cam2 noise | 10% cam2 deleted |",
        "|---|---|---|---|---|---|---|",
    ]
    for clip in clips:
        take = make_take(work, clip, clip_path(clip), size)
        n = len(read_trc(take / "truth.trc").points)
        rng = np.random.default_rng(2)
        tenth = sorted(rng.choice(np.arange(1, n), size=max(1, round(n / 10)), replace=False).tolist())
        cells = []
        for kind, tracker in ((None, PLAIN), (None, TrackerOptions()), ("black", None), ("noise", None),
                              ("deleted", None)):  # fmt: skip
            src = take if kind is None else damage(take, work / "faulty" / f"{clip}-{kind}", kind, tenth)
            options = RunOptions(tracker=tracker or TrackerOptions(), use_masks=False)
            r = run(src, work / "results" / f"{clip}-{kind}-{tracker is PLAIN}", options)
            err = r["err"]
            cells.append(f"{np.mean(err < threshold):.2f} ({err.mean():.0f} mm)")
        rows.append(f"| {clip} | {n} | " + " | ".join(cells) + " |")
        print(rows[-1], flush=True)
    return rows


# --- the long take ----------------------------------------------------------------------------


def long_take(work: Path, clip: str, size, frames: int, eased: bool = True) -> list[str]:
    tag = f"{clip}_{'eased' if eased else 'sharp'}{frames}"
    take = make_take(work, tag, palindrome(read_trc(clip_path(clip)), frames, eased), size)
    out = work / "results" / f"long_{tag}"
    samples = []

    def progress(outcome, total):
        if (outcome.frame + 1) % 100 == 0:
            samples.append((outcome.frame + 1, rss_mb()))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        track_take(take, out, init_trc=take / "truth.trc", progress=progress)
        wall = time.perf_counter() - t0
    res = read_results(out)
    err = evaluate_run(res, read_trc(take / "truth.trc")).per_frame_mm
    flagged = sum(1 for r in res.diagnostics if r["failed"] == "1")
    rows = [
        f"long take: {clip} forward and backward ({'eased' if eased else 'sharp'} turns), {len(err)} frames, 6 cameras {size[0]}x{size[1]}, "
        f"{wall:.0f} s ({len(err) / wall:.1f} fps), flagged frames {flagged}",
        f"  MPJPE first 100 frames {err[:100].mean():.1f} mm (max {err[:100].max():.1f}), "
        f"last 100 {err[-100:].mean():.1f} mm (max {err[-100:].max():.1f}), all {err.mean():.1f} mm",
        "  MPJPE per 100 frames: "
        + ", ".join(f"{err[i : i + 100].mean():.1f}" for i in range(0, len(err), 100)),
        "  RSS (MB) after frame: " + ", ".join(f"{f}: {m:.0f}" for f, m in samples),
    ]
    if len(samples) >= 2:
        (f0, m0), (f1, m1) = samples[0], samples[-1]
        rows.append(
            f"  RSS growth {m1 - m0:+.1f} MB from frame {f0} to {f1} ({(m1 - m0) / (f1 - f0) * 100:+.2f} MB per 100 frames)"
        )

    # resume: stop at half way, resume, compare with the unbroken run
    broken = work / "results" / f"long_{tag}_resumed"
    if broken.exists():
        shutil.rmtree(broken)

    class Stop(Exception):
        pass

    def stop(outcome, total):
        if outcome.frame == frames // 2 - 1:
            raise Stop

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            track_take(take, broken, init_trc=take / "truth.trc", progress=stop)
        except Stop:
            pass
        track_take(take, broken, init_trc=take / "truth.trc", resume=True)
    other = read_results(broken)
    dq = np.abs(other.q - res.q).max()
    same_flags = [a["flags"] for a in res.diagnostics] == [b["flags"] for b in other.diagnostics]
    identical = (out / "q.csv").read_bytes() == (broken / "q.csv").read_bytes()
    rows.append(
        f"  resumed at frame {frames // 2}: max |q - q_unbroken| = {dq:.2g}, q.csv identical: {identical}, "
        f"flags identical: {same_flags}"
    )
    for line in rows:
        print(line, flush=True)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--work", default="/tmp/bench_reliability")
    p.add_argument("--size", default="640x480")
    p.add_argument("--clips", nargs="*", default=["walk", "run", "kick", "punch", "dance_a"])
    p.add_argument("--long-frames", type=int, default=700)
    p.add_argument("--long-clips", nargs="*", default=["walk", "dance_a"])
    p.add_argument("--sharp-turns", action="store_true", help="long takes turn within one frame")
    p.add_argument("--threshold-mm", type=float, default=30.0)
    p.add_argument("--skip-long", action="store_true")
    p.add_argument("--skip-faults", action="store_true")
    p.add_argument("--skip-clips", action="store_true")
    p.add_argument("--only-walk-out", action="store_true", help="of the fault table, only the walk-out row")
    args = p.parse_args()
    size = tuple(int(v) for v in args.size.split("x"))
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    print(
        f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, numpy {np.__version__}, OpenCV {cv2.__version__}, "
        f"{platform.system()} {platform.release()}"
    )
    print(
        f"settings: 6 cameras {size[0]}x{size[1]}, default RunOptions (workers 1), tracked = per-frame "
        f"MPJPE < {args.threshold_mm:.0f} mm against truth.trc; init from truth.trc frame 0 (IK, scaling)"
    )
    if not args.skip_faults:
        print("\nfaults (walk):")
        fault_table(work, size, args.threshold_mm, args.only_walk_out)
    if not args.skip_clips:
        print("\nfraction of frames tracked (mean MPJPE), background subtraction:")
        clip_table(work, args.clips, size, args.threshold_mm)
    if not args.skip_long:
        for clip in args.long_clips:
            print()
            long_take(work, clip, size, args.long_frames, eased=not args.sharp_turns)


if __name__ == "__main__":
    main()
