"""A synthetic take made to look like real video, with ground truth: MPJPE per silhouette source.

The take: a shipped motion clip rendered on a body that is *not* the tracker's (the clip's
proportions, every cone's radii scaled by ``--girth``), in a cluttered room, with sensor noise,
and no empty-scene frames, so background subtraction has only the take itself. Its masks are
written too: the "masks" row is the ceiling (perfect silhouettes).

Rows: silhouette source (masks / temporal / segmenter) x start (the truth's first frame as an
init TRC, or the automatic start from detected keypoints) x keypoint term (on / off; only the
segmenter gives keypoints). Figures: MPJPE on the 12 limb joints and on all 17 keypoints
(against truth.trc), frames beyond 30 mm, flagged frames, fps.

    python bench/bench_synthetic_video.py [--clip walk] [--frames 60] [--cameras 4]

The segmenter rows need the ``video`` extra; MediaPipe finds the faceless rendered body in
most views but not all, and it cannot tell its left from its right (no face): the automatic
start may then be the mirror pose, which this table shows as it is.
"""

from __future__ import annotations

import argparse
import platform
import re
import sys
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_tracking import clip_path  # noqa: E402

from tracker.body import Body  # noqa: E402
from tracker.camera.rig import Rig  # noqa: E402
from tracker.errors import TrackerError  # noqa: E402
from tracker.evidence import segmenter  # noqa: E402
from tracker.fit.solver import SolverOptions  # noqa: E402
from tracker.ik import fit_sequence  # noqa: E402
from tracker.io.qcsv import read_q_csv  # noqa: E402
from tracker.io.trc import read_trc, write_trc  # noqa: E402
from tracker.pipeline.options import RunOptions  # noqa: E402
from tracker.pipeline.track_take import track_take  # noqa: E402
from tracker.synth import SynthOptions, write_synthetic_take  # noqa: E402
from tracker.track.tracker import TrackerOptions  # noqa: E402

LIMBS = ("RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist",
         "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle")  # fmt: skip


def girthier(body: Body, factor: float) -> Body:
    """The body with every cone's radii a, b multiplied by ``factor``."""

    def scale(match):
        return f'{match.group(1)}="{float(match.group(2)) * factor:.6g}"'

    xml = re.sub(r'\b(a|b)="([-0-9.eE+]+)"', scale, body.description.xml)
    return Body.from_xml(xml, source=f"girth x{factor}")


def render(clip: str, frames: int, cameras: int, girth: float, out: Path) -> tuple[Path, Body]:
    trc = read_trc(clip_path(clip))
    n = min(frames, trc.points.shape[0])

    trc = trc.first(n)
    body, qs, _ = fit_sequence(Body.from_urdf(), trc, restart=None)
    body = girthier(body, girth)
    rig = Rig.ring(cameras, (640, 480))
    opts = SynthOptions(noise_sigma=3.0, clutter=40, seed=7, background_frames=0, masks=True)
    write_synthetic_take(out, body, qs, rig, rate=trc.rate, options=opts, overwrite=True)
    return out, body


def mpjpe(folder: Path, truth) -> tuple[float, float, int]:
    body = Body.from_urdf(folder / "body.urdf")
    _, qs, _ = read_q_csv(folder / "q.csv")
    est = np.stack([body.keypoints(q) for q in qs])
    names = [n for n in body.keypoint_names if n in truth.names]
    ref = truth.points[: len(qs)][:, [truth.names.index(n) for n in names]]
    err = np.linalg.norm(est[:, [body.keypoint_names.index(n) for n in names]] - ref, axis=2) * 1e3
    limb = [names.index(n) for n in LIMBS]
    return float(err[:, limb].mean()), float(err.mean()), int((err.mean(1) > 30).sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--clip", default="walk")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--cameras", type=int, default=4)
    ap.add_argument("--girth", type=float, default=1.2)
    ap.add_argument("--out", default=None)
    ap.add_argument("--weights", default="", help="also these keypoint weights, e.g. 2,5,50 (segmenter rows)")
    ap.add_argument("--only-weights", action="store_true", help="only the keypoint-weight rows")
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="bench_synvid_"))
    t = time.perf_counter()
    take, _ = render(args.clip, args.frames, args.cameras, args.girth, out / "take")
    render_s = time.perf_counter() - t
    truth = read_trc(take / "truth.trc")
    init = out / "init.trc"
    write_trc(init, truth.names, truth.points[:1], rate=truth.rate)
    base = SolverOptions()
    w0 = base.keypoint_weight
    # (silhouettes, start, keypoint term, its weight, RunOptions.calibrate)
    rows = [("masks", "truth", True, w0, "auto"), ("temporal", "truth", True, w0, "auto")]
    rows = [] if args.only_weights else rows
    if segmenter.available():
        if not args.only_weights:
            rows += [
                ("segmenter", "truth", True, w0, "auto"),
                ("segmenter", "truth", False, w0, "auto"),
                ("segmenter", "auto", True, w0, "off"),
                ("segmenter", "auto", True, w0, "auto"),  # calibrated: the automatic start's default
                ("segmenter", "auto", True, w0, "auto", {"landmarks": False}),
                ("segmenter", "auto", True, w0, "auto", {"segmenter_video": False}),
            ]
        rows += [("segmenter", "truth", True, float(w), "auto") for w in args.weights.split(",") if w]
    else:
        print('segmenter rows skipped: pip install -e ".[video]"')
    table = []
    for source, start, keypoints, weight, calibrate, *more in rows:
        extra = more[0] if more else {}
        name = f"{source}-{start}-{'kp' if keypoints else 'nokp'}-w{weight:g}-cal{calibrate}" + "".join(
            f"-{k}" for k in extra
        )
        solver = replace(base, keypoints=keypoints, keypoint_weight=weight)
        options = RunOptions(
            silhouettes=source, tracker=TrackerOptions(solver=solver), workers=1, calibrate=calibrate, **extra
        )
        calibrated = calibrate == "on" or (calibrate == "auto" and start == "auto")
        label = f"{start}{', calibrated' if calibrated else ''}" + "".join(
            f", {k}={v}" for k, v in extra.items()
        )
        t = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                s = track_take(
                    take, out / name, init_trc=init if start.startswith("truth") else None, options=options
                )
        except TrackerError as exc:
            table.append((source, label, keypoints, weight, None, str(exc)))
            continue
        wall = time.perf_counter() - t
        table.append((source, label, keypoints, weight, (mpjpe(out / name, truth), s, wall), ""))
    print(
        f"machine: {platform.node()} {platform.processor() or platform.machine()}, python {platform.python_version()}"
    )
    print(f"take: {args.clip}, {args.frames} frames, {args.cameras} cameras 640x480, cone radii x{args.girth}, "
          f"clutter 40, noise 3, no empty-scene frames (rendered in {render_s:.0f} s)")  # fmt: skip
    print()
    print(
        "| silhouettes | start | keypoint term | MPJPE limbs (mm) | MPJPE all (mm) | frames > 30 mm | flagged | fps |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for source, start, keypoints, weight, res, err in table:
        kp = f"weight {weight:g}" if keypoints else "off"
        if res is None:
            print(f"| {source} | {start} | {kp} | failed: {err} | | | | |")
            continue
        (limb, allj, lost), s, wall = res
        print(f"| {source} | {start} | {kp} | {limb:.1f} | {allj:.1f} | {lost} of {s['frames']} | "
              f"{s['flagged_frames']} | {s['frames'] / wall:.1f} |")  # fmt: skip
    print(f"\nresults in {out}")


if __name__ == "__main__":
    main()
