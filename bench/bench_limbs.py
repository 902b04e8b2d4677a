"""Benchmark: the lost-limb search on induced losses, against the chamfer fit alone.

For frames of synthetic takes of the shared clips (6 cameras 640x480, noise, background
subtraction), one limb of the true pose is replaced by a lost posture: an arm folded against
the chest (shoulder flexion 0.3, abduction 0, rotation 0, elbow 2.2 rad: inside the torso's
silhouette in most views) or a leg swung to the other leg (hip flexion 0, abduction -0.2,
knee 0). From there the frame solver alone, and the solver followed by ``search_limbs``, fit
the frame's evidence (built around the lost pose's box, as the tracker would). A limb is found
when its end keypoint (wrist / ankle) ends within 5 cm of the truth. Also times the search and
draws one case's silhouette disagreement before and after (docs/img/limb_search.png).

    python bench/bench_limbs.py [--clips walk punch ...] [--every 8] [--figure docs/img/limb_search.png]

``--prune`` also runs, on the same cases, the pruned search (``LimbSearchOptions(prune=True)``:
only promising limbs refitted) and prints its found rates and times beside the default's;
``--variant girdle_grid=0,min_gain=0.05`` does the same for any other ``LimbSearchOptions``
fields (``--variant stop_early=false``: every limb refitted in every round).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import cv2
import numpy as np
from bench_tracking import clip_path  # the shared clips, or the package's copies

from tracker.body import Body
from tracker.evidence.builder import EvidenceBuilder
from tracker.fit.limbs import LIMB_JOINTS, LimbSearchOptions, SilhouetteModel, search_limbs
from tracker.fit.solver import FrameSolver
from tracker.io.qcsv import read_q_csv
from tracker.io.take import open_take
from tracker.synth.clip import synthesise_take
from tracker.track.tracker import Tracker

LOST = {
    "left_arm": (0.3, 0.0, 0.0, 2.2),
    "right_arm": (0.3, 0.0, 0.0, 2.2),
    "left_leg": (0.0, -0.2, 0.0, 0.0),
    "right_leg": (0.0, -0.2, 0.0, 0.0),
}
END = {"left_arm": "LWrist", "right_arm": "RWrist", "left_leg": "LAnkle", "right_leg": "RAnkle"}


def take_for(clip: str, root: Path) -> Path:
    take = root / clip / "take"
    if not (take / "truth_q.csv").is_file():
        synthesise_take(clip_path(clip), take, cameras=6, size=(640, 480), noise=3.0, seed=1)
    return take


def lose(body: Body, q: np.ndarray, limb: str) -> np.ndarray:
    lost = q.copy()
    for name, value in zip(LIMB_JOINTS[limb], LOST[limb], strict=True):
        i = 7 + body.joint_names.index(name)
        lost[i] = np.clip(value, body.lower[i], body.upper[i])
    return lost


def figure(model: SilhouetteModel, before: np.ndarray, after: np.ndarray, path: Path) -> None:
    """Per view: grey = agree, red = person left uncovered, blue = model on background."""
    rows = []
    for q in (before, after):
        tiles = []
        for obs, mask in zip(model.observed, model.draw(q), strict=True):
            tile = np.full(obs.shape + (3,), 255, np.uint8)
            tile[(obs > 0) & (mask > 0)] = (170, 170, 170)
            tile[(obs > 0) & (mask == 0)] = (40, 40, 220)
            tile[(obs == 0) & (mask > 0)] = (220, 120, 30)
            h, w = obs.shape
            scale = 200 / h
            tiles.append(cv2.resize(tile, (max(1, round(w * scale)), 200), interpolation=cv2.INTER_NEAREST))
        row = np.hstack([np.pad(t, ((4, 4), (4, 4), (0, 0)), constant_values=255) for t in tiles])
        rows.append(row)
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0)), constant_values=255) for r in rows]
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.vstack(rows))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", nargs="+", default=["walk", "run", "kick", "punch", "dance_a"])
    parser.add_argument("--every", type=int, default=8, help="every N-th frame of each clip")
    parser.add_argument("--work", default="bench_out/limbs")
    parser.add_argument("--figure", default="docs/img/limb_search.png")
    parser.add_argument("--prune", action="store_true", help="also the pruned search, same cases")
    parser.add_argument("--variant", default="", help="also a search with these LimbSearchOptions, "
                        "name=value[,name=value], same cases (instead of --prune's)")  # fmt: skip
    args = parser.parse_args()
    root = Path(args.work)
    print("# bench_limbs")
    print(f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cpus, "
          f"python {platform.python_version()}, numpy {np.__version__}")  # fmt: skip
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print("settings: 6 cameras 640x480, noise sigma 3, background subtraction, evidence in the lost pose's "
          "region of interest (grown where cut), truth body, found = end keypoint within 5 cm")  # fmt: skip
    options = LimbSearchOptions()
    pruned = LimbSearchOptions(prune=True)
    if args.variant:
        fields = dict(kv.split("=") for kv in args.variant.split(","))

        def value(name, text):  # the field's type; "False" is not bool("False")
            kind = type(getattr(options, name))
            if kind is bool:
                if text.lower() not in ("true", "false", "1", "0"):
                    raise SystemExit(f"--variant {name}: true or false, got {text!r}")
                return text.lower() in ("true", "1")
            return kind(text)

        pruned = LimbSearchOptions(**{k: value(k, v) for k, v in fields.items()})
        print(f"variant: {fields}")
    rows, rows_x, drawn = [], [], False
    for clip in args.clips:
        take = take_for(clip, root)
        body = Body.from_urdf(take / "truth_body.urdf")
        opened = open_take(take)
        rig, tf = opened.rig, opened.frames
        _, qt, _ = read_q_csv(take / "truth_q.csv")
        builder = EvidenceBuilder.from_take(tf, use_masks=False)
        solver = FrameSolver(body, rig)
        boxes_of = Tracker(body, rig, qt[0]).predicted_boxes
        for f in range(0, len(qt), args.every):
            for limb in LIMB_JOINTS:
                lost = lose(body, qt[f], limb)
                end = body.keypoint_names.index(END[limb])
                truth_end = body.keypoints(qt[f])[end]

                def err(q, body=body, end=end, truth_end=truth_end):
                    return 100.0 * float(np.linalg.norm(body.keypoints(q)[end] - truth_end))  # cm

                if err(lost) < 10.0:
                    continue  # the truth is already near the lost posture
                ev = builder.take_frame(tf, f, boxes_of(lost))
                per = [ev[n] for n in rig.names]
                alone = solver.fit(lost, per)
                t0 = time.perf_counter()
                found, before, after, changed = search_limbs(solver, alone.q, per, options)
                dt = time.perf_counter() - t0
                final = found.q if found is not None else alone.q
                rows.append((clip, limb, err(lost), err(alone.q), err(final), dt, limb in changed))
                if args.prune or args.variant:
                    t0 = time.perf_counter()
                    found_x, *_ = search_limbs(solver, alone.q, per, pruned)
                    dt_x = time.perf_counter() - t0
                    final_x = found_x.q if found_x is not None else alone.q
                    rows_x.append((clip, limb, err(lost), err(alone.q), err(final_x), dt_x))
                if not drawn and limb == "right_arm" and found is not None and err(final) < 5.0:
                    figure(SilhouetteModel(body, rig, per, scale=1.0), alone.q, final, Path(args.figure))
                    drawn = True
        builder.close()
        tf.close()
    print()
    print(f"{'clip':<8} {'limb':<10} {'cases':>5} {'start cm':>8} {'fit alone: found':>16} {'+ search: found':>15} "
          f"{'median cm':>9} {'search ms':>9}")  # fmt: skip
    table = {}
    for r in rows:
        table.setdefault((r[0], r[1]), []).append(r)
    for (clip, limb), rs in table.items():
        a = np.array([[r[2], r[3], r[4], r[5]] for r in rs])
        print(f"{clip:<8} {limb:<10} {len(rs):5d} {np.median(a[:, 0]):8.1f} {np.mean(a[:, 1] < 5):16.2f} "
              f"{np.mean(a[:, 2] < 5):15.2f} {np.median(a[:, 2]):9.1f} {1e3 * np.median(a[:, 3]):9.0f}")  # fmt: skip
    a = np.array([[r[2], r[3], r[4], r[5]] for r in rows])
    print()
    print(f"all: {len(rows)} cases, found by the fit alone {np.mean(a[:, 1] < 5):.2f}, with the search "
          f"{np.mean(a[:, 2] < 5):.2f}; search median {1e3 * np.median(a[:, 3]):.0f} ms "
          f"(max {1e3 * a[:, 3].max():.0f} ms)")  # fmt: skip
    if rows_x:
        x = np.array([[r[4], r[5]] for r in rows_x])
        arms = np.array([r[1] in ("left_arm", "right_arm") for r in rows])
        print(f"{'variant' if args.variant else 'pruned'} search, same {len(rows_x)} cases: found {np.mean(x[:, 0] < 5):.2f} "
              f"(arms {np.mean(x[arms, 0] < 5):.2f}, legs {np.mean(x[~arms, 0] < 5):.2f}); median "
              f"{1e3 * np.median(x[:, 1]):.0f} ms (max {1e3 * x[:, 1].max():.0f} ms); default: arms "
              f"{np.mean(a[arms, 2] < 5):.2f}, legs {np.mean(a[~arms, 2] < 5):.2f}; median time ratio "
              f"default / other {np.median(a[:, 3] / x[:, 1]):.1f}")  # fmt: skip
    print(f"load average after {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    if drawn:
        print(
            f"figure: {args.figure} (top: fit alone, bottom: after the search; red = person uncovered, "
            "blue = model on background)"
        )


if __name__ == "__main__":
    main()
