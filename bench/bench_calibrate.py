"""Subject calibration on takes rendered with a changed body: shape errors, silhouettes, MPJPE.

Each take: a shipped clip retargeted onto the clip-scaled body, whose cone radii are then
changed by up to +-20 % and segment lengths by up to +-5 % (``tracker.synth.subject``), rendered
in a ring of cameras (masks). The start is the tracker's with an init TRC
(IK of truth.trc, lengths scaled from its keypoints, the default girth). Rows per take:

- shape: mean / max relative error of the cone half-axes and segment lengths, start vs
  calibrated (the clavicle's radii left out: its cone lies inside the torso's);
- silhouette disagreement at the true poses of the calibration frames, start / calibrated /
  true body (the floor the images allow);
- MPJPE (17 keypoints, mm) tracking with the start body (``--no-calibrate``, today's default),
  the calibrated body (``--calibrate``) and the true body (the matched-body baseline);
- calibration time;
- per search variant (``--searches``, ``SEARCHES``), the MPJPE tracking with the calibrated
  body (all / arms / the rest) and the lost-limb search's time per call (every call of
  ``tracker.track.tracker.search_limbs`` timed).

    python bench/bench_calibrate.py [--clip walk] [--frames 40] [--cameras 4] [--seeds 1,2]
        [--rig ring|irregular] [--no-masks] [--searches before,default]

``--rig irregular``: ``tracker.synth.rigs.irregular_rig``, five cameras placed unevenly, with
lens distortion (``--cameras`` ignored); ``--no-masks``: the takes have no masks/, the runs
subtract the empty-scene frame.

Two renderers: ours (cones: the inverse crime, the model can match the images exactly) and
``tracker.synth.capsules`` (round cones: circular cross-sections, rounded ends); on the latter
"true body" is the cone body the capsules were made from, the closest the model gets.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import tracker.track.tracker
from tracker.body import Body
from tracker.camera.rig import Rig
from tracker.fit.limbs import LimbSearchOptions
from tracker.fit.shape_fit import disagreement
from tracker.ik.subject import fit_sequence
from tracker.io.qcsv import read_q_csv
from tracker.io.trc import Trc, read_trc
from tracker.pipeline.calibrate_take import calibrate_take, frame_evidence
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import calibration_start, track_take
from tracker.synth.capsules import write_capsule_take
from tracker.synth.clip import shipped_clip
from tracker.synth.rigs import irregular_rig
from tracker.synth.scene import SynthOptions
from tracker.synth.subject import changed_body, shape_errors
from tracker.synth.writer import write_synthetic_take
from tracker.track.tracker import TrackerOptions

#: Lost-limb searches compared on the calibrated runs: without the clavicle stage (the
#: default), with it (``girdle_grid=3``), and with it accepting a search's pose for a 5 % gain
#: (instead of 15 %) with three clavicle candidates kept.
SEARCHES = {
    "before": LimbSearchOptions(girdle_grid=0),
    "default": LimbSearchOptions(),
    "girdle": LimbSearchOptions(girdle_grid=3),
    "gain5": LimbSearchOptions(girdle_grid=3, min_gain=0.05, girdle_keep=3),
}

#: Keypoints of the arms (``mpjpe``'s split): on the capsule takes they carry the error.
ARM_KEYPOINTS = ("RShoulder", "LShoulder", "RElbow", "LElbow", "RWrist", "LWrist")


def mpjpe(result: Path, truth: Trc, split: bool = False):
    """MPJPE in mm of a result folder against the truth TRC; with ``split``, (all, arms, rest)."""
    body = Body.from_urdf(result / "body.urdf")
    _, qs, _ = read_q_csv(result / "q.csv")
    names = [n for n in body.keypoint_names if n in truth.names]
    est = np.stack([body.keypoints(q) for q in qs])[:, [body.keypoint_names.index(n) for n in names]]
    ref = truth.points[: len(qs)][:, [truth.names.index(n) for n in names]]
    err = np.linalg.norm(est - ref, axis=2) * 1e3
    if not split:
        return float(err.mean())
    arms = np.array([n in ARM_KEYPOINTS for n in names])
    return float(err.mean()), float(err[:, arms].mean()), float(err[:, ~arms].mean())


def make_take(out: Path, clip: str, frames: int, cameras: int, seed: int, renderer: str = "cones",
              rig: str = "ring", masks: bool = True):  # fmt: skip
    trc = read_trc(shipped_clip(clip))
    n = min(frames, trc.points.shape[0])
    trc = trc.first(n)
    clip_body, _, _ = fit_sequence(Body.from_urdf(), trc, restart=None)
    true, _ = changed_body(clip_body, np.random.default_rng(seed))
    _, qs, _ = fit_sequence(true, trc, scale=False, restart=None)
    rig = irregular_rig((320, 240)) if rig == "irregular" else Rig.ring(cameras, (320, 240))
    if renderer == "capsules":
        write_capsule_take(out, true, qs, rig, rate=trc.rate, seed=seed, masks=masks)
    else:
        opts = SynthOptions(noise_sigma=2.0, seed=seed, masks=masks, background_frames=0 if masks else 1)
        write_synthetic_take(out, true, qs, rig, rate=trc.rate, options=opts, overwrite=True)
    return true, qs


class SearchTimer:
    """Times every call of the tracker's lost-limb search (``tracker.track.tracker.search_limbs``)."""

    def __init__(self):
        self.seconds: list[float] = []

    def __enter__(self):
        self._search = tracker.track.tracker.search_limbs

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return self._search(*args, **kwargs)
            finally:
                self.seconds.append(time.perf_counter() - t0)

        tracker.track.tracker.search_limbs = timed
        return self

    def __exit__(self, *exc):
        tracker.track.tracker.search_limbs = self._search


def errs(body: Body, true: Body) -> tuple[float, float, float, float]:
    e = shape_errors(body, true)
    r = 100 * np.abs(list(e["radii"].values()))
    s = 100 * np.abs(list(e["lengths"].values()))
    return r.mean(), r.max(), s.mean(), s.max()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--clip", default="walk")
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--cameras", type=int, default=4)
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument(
        "--renderers", default="cones,capsules", help="cones (ours) and/or capsules (round cones)"
    )
    ap.add_argument("--rig", default="ring", choices=("ring", "irregular"))
    ap.add_argument("--no-masks", action="store_true", help="background subtraction, no masks/")
    ap.add_argument("--searches", default="before,default", help=f"among {', '.join(SEARCHES)}")
    args = ap.parse_args()
    searches = args.searches.split(",")
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}, "
          f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")  # fmt: skip
    cams = (
        "5 irregular cameras (distortion)" if args.rig == "irregular" else f"{args.cameras} cameras in a ring"
    )
    print(
        f"clip {args.clip}, {args.frames} frames, {cams} 320x240, {'no masks' if args.no_masks else 'masks'}"
    )
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        runs = [(r, int(s)) for r in args.renderers.split(",") for s in args.seeds.split(",")]
        for renderer, seed in runs:
            take = Path(tmp) / f"take{renderer}{seed}"
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                true, qs = make_take(take, args.clip, args.frames, args.cameras, seed, renderer, args.rig,
                                     not args.no_masks)  # fmt: skip
            truth = read_trc(take / "truth.trc")
            opts = RunOptions(calibrate="off")
            body, q0, source = calibration_start(take, opts, init_trc=take / "truth.trc")
            t0 = time.perf_counter()
            cal = calibrate_take(take, body, q0, opts, source, init_trc=take / "truth.trc")
            seconds = time.perf_counter() - t0
            ev, rig = frame_evidence(take, cal.frames, opts, source)
            dis = [np.mean([disagreement(b, rig, e, qs[i]) for e, i in zip(ev, cal.frames, strict=True)])
                   for b in (body, cal.result.body, true)]  # fmt: skip
            mp, search_ms = {}, {}
            runs = [("start", dict(init_trc=take / "truth.trc", options=opts)),
                    ("true body", dict(init_trc=take / "truth.trc", body=true,
                                       options=RunOptions(calibrate="off", scale=False)))]  # fmt: skip
            for search in searches:
                limbs = TrackerOptions(limbs=SEARCHES[search])
                runs.append((f"calibrated {search}", dict(init_trc=take / "truth.trc",
                             options=RunOptions(calibrate="on", tracker=limbs))))  # fmt: skip
            for name, kwargs in runs:
                with warnings.catch_warnings(), SearchTimer() as timer:
                    warnings.simplefilter("ignore")
                    track_take(take, Path(tmp) / f"r{renderer}{seed}{name}", **kwargs)
                mp[name] = mpjpe(Path(tmp) / f"r{renderer}{seed}{name}", truth, split=True)
                search_ms[name] = (1e3 * np.mean(timer.seconds) if timer.seconds else 0.0, len(timer.seconds))
            mp["calibrated"] = mp[f"calibrated {searches[-1]}"]
            rows.append((f"{renderer} {seed}", errs(body, true), errs(cal.result.body, true), dis, mp, seconds,
                         cal.result.iterations, search_ms))  # fmt: skip
            print(f"done: {rows[-1]}", flush=True)
    print()
    print(
        "take       | radii err % mean/max: start -> calibrated | lengths err % mean/max: start -> calibrated"
    )
    for seed, e0, e1, *_ in rows:
        print(f"{seed:10s} | {e0[0]:5.1f} /{e0[1]:5.1f} -> {e1[0]:5.1f} /{e1[1]:5.1f}        "
              f"| {e0[2]:4.1f} /{e0[3]:4.1f} -> {e1[2]:4.1f} /{e1[3]:4.1f}")  # fmt: skip
    print()
    print(
        "take       | disagreement at true pose %: start / calibrated / true | MPJPE mm: start / calibrated / true | calib s (iters)"
    )
    for seed, _, _, dis, mp, seconds, it, _ in rows:
        print(f"{seed:10s} | {100 * dis[0]:5.2f} / {100 * dis[1]:5.2f} / {100 * dis[2]:5.2f}"
              f"                       | {mp['start'][0]:5.1f} / {mp['calibrated'][0]:5.1f} / {mp['true body'][0]:5.1f}"
              f"                 | {seconds:5.1f} ({it})")  # fmt: skip
    print()
    print(
        "take       | MPJPE mm of the arms (shoulders, elbows, wrists) / the rest: start | calibrated | true body"
    )
    for seed, _, _, _, mp, _, _, _ in rows:
        print(
            f"{seed:10s} | "
            + " | ".join(f"{mp[k][1]:5.1f} / {mp[k][2]:5.1f}" for k in ("start", "calibrated", "true body"))
        )
    print()
    print(f"(calibrated = with the search '{searches[-1]}')")
    print("take       | search       | MPJPE mm calibrated: all / arms / rest | search ms per call (calls)")
    for seed, _, _, _, mp, _, _, search_ms in rows:
        for search in searches:
            m, (ms, n) = mp[f"calibrated {search}"], search_ms[f"calibrated {search}"]
            print(
                f"{seed:10s} | {search:12s} | {m[0]:5.1f} / {m[1]:5.1f} / {m[2]:5.1f}                  | {ms:5.0f} ({n})"
            )


if __name__ == "__main__":
    main()
