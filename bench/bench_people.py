"""Several people: two of our bodies crossing in front of each other, against each tracked alone.

For each motion pair, a synthetic take of the two (``tracker.synth.people``; ring of 5 cameras,
320 x 240, the first person heading +x at y = +0.35 m, the second heading -x at y = -0.35 m, so
that they pass each other and hide each other in some views) is tracked with
``tracker track --max-people 2`` (``tracker.pipeline.people_take``, from each person's truth
TRC). Each person is also rendered alone into the same cameras (same scene seed) and tracked by
the single-person run from the same TRC: the baseline, measured in the same run.

Figures: MPJPE per person (mm, mean over frames) together and alone, their ratio, swaps (frames
in which a person's keypoints lie nearer the other's truth than its own), the largest share of
a person's silhouette the other hides in a view, the time per person-frame together ("s/pf")
against the single-person run's time per frame ("s/f 1p"), and per pair the time of the frame
loop together against the sum of both single-person loops (wall times, 1 worker).

    python bench/bench_people.py [--frames 30] [--pairs walk:kick,walk:punch,kick:punch] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from tracker.body import Body
from tracker.camera.rig import Rig
from tracker.io.qcsv import read_q_csv
from tracker.io.results import read_results
from tracker.io.trc import read_trc
from tracker.pipeline.evaluation import evaluate_run
from tracker.pipeline.options import RunOptions
from tracker.pipeline.people_take import track_people
from tracker.pipeline.track_take import track_take
from tracker.synth.clip import shipped_clip
from tracker.synth.people import SynthPerson, synthesise_people_take, write_people_take
from tracker.synth.scene import SynthOptions

SHARED = Path(
    os.environ.get("TRACKER_MOTIONS") or Path(__file__).resolve().parents[2] / "shared" / "data" / "motions"
)
OPTIONS = RunOptions(calibrate="off", workers=1, init_up="z")
SEED = 7


def clip(name: str):
    """A shipped clip, else one of the shared motions."""
    shared = SHARED / f"{name}.trc"
    return read_trc(shared if shared.is_file() else shipped_clip(name), up="z")


def heading_deg(trc) -> float:
    """The clip's net horizontal direction of travel (Hip, first to last frame), degrees."""
    hip = trc.names.index("Hip")
    d = trc.points[-1, hip] - trc.points[0, hip]
    return float(np.degrees(np.arctan2(d[1], d[0]))) if np.hypot(d[0], d[1]) > 0.1 else 0.0


def run_pair(a: str, b: str, frames: int, root: Path) -> list[dict]:
    ta, tb = clip(a), clip(b)
    placements = [(-0.3, 0.35, -heading_deg(ta)), (0.25, -0.35, 180.0 - heading_deg(tb))]
    take = root / f"{a}_{b}"
    synthesise_people_take([ta, tb], take, placements, frames=frames, seed=SEED)
    trcs = [take / "people" / f"person_{k:02d}" / "truth.trc" for k in range(2)]
    t0 = time.perf_counter()
    record = track_people(take, root / f"{a}_{b}_out", init_trcs=trcs, max_people=2, options=OPTIONS)
    total_s = time.perf_counter() - t0
    meta = json.loads((take / "people" / "people.json").read_text())
    truths = [read_trc(t) for t in trcs]
    rig = Rig.load(take / "calibration.toml")
    rows = []
    for k, name in enumerate((a, b)):
        folder = take / "people" / f"person_{k:02d}"
        body, qs = Body.from_urdf(folder / "truth_body.urdf"), read_q_csv(folder / "truth_q.csv")[1]
        alone = root / f"{a}_{b}_alone{k}"
        write_people_take(alone, [SynthPerson(body, qs)], rig, rate=ta.rate, options=SynthOptions(seed=SEED))
        single = track_take(alone, root / f"{a}_{b}_alone{k}_out", init_trc=trcs[k], options=OPTIONS)
        base = evaluate_run(read_results(root / f"{a}_{b}_alone{k}_out"), truths[k])
        res = read_results(root / f"{a}_{b}_out" / f"person_{k:02d}")
        together = evaluate_run(res, truths[k])
        own = np.linalg.norm(res.keypoints - truths[k].points, axis=2).mean(axis=1)
        other = np.linalg.norm(res.keypoints - truths[1 - k].points, axis=2).mean(axis=1)
        rows.append({
            "pair": f"{a}+{b}", "person": k, "motion": name,
            "frames": record["people"][k]["frames"],
            "hidden_max": max(meta["people"][k]["occluded_fraction_max_per_view"].values()),
            "mpjpe_together_mm": together.mpjpe_mm, "mpjpe_alone_mm": base.mpjpe_mm,
            "ratio": together.mpjpe_mm / base.mpjpe_mm, "swaps": int(np.count_nonzero(own >= other)),
            "s_per_person_frame": record["loop_s"] / sum(p["frames"] for p in record["people"]),
            "s_per_frame_alone": 1.0 / single["fps"], "total_s": total_s,
        })  # fmt: skip
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--pairs", default="walk:kick,walk:punch,kick:punch")
    ap.add_argument("--out", default=None, help="keep the takes and results here")
    args = ap.parse_args()
    pairs = [tuple(p.split(":")) for p in args.pairs.split(",")]
    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_people_"))
    root.mkdir(parents=True, exist_ok=True)
    rows = [r for a, b in pairs for r in run_pair(a, b, args.frames, root)]
    print(f"machine: {platform.machine()} {platform.processor() or ''} {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, {platform.system()}")  # fmt: skip
    print(
        f"settings: 5-camera ring 320x240, {args.frames} frames per take, seed {SEED}, masks, "
        "no shape calibration, 1 worker, PeopleOptions() defaults (ordered, 2 passes)"
    )
    head = f"{'pair':<12} {'person':<7} {'hidden':>6} {'together':>9} {'alone':>7} {'ratio':>6} {'swaps':>5} {'s/pf':>6} {'s/f 1p':>6} {'time x':>6}"
    print(head)
    for r in rows:
        print(f"{r['pair']:<12} {r['person']} {r['motion']:<5} {100 * r['hidden_max']:5.0f}% "
              f"{r['mpjpe_together_mm']:7.1f}mm {r['mpjpe_alone_mm']:5.1f}mm {r['ratio']:6.2f} {r['swaps']:5d} "
              f"{r['s_per_person_frame']:6.3f} {r['s_per_frame_alone']:6.3f} "
              f"{r['s_per_person_frame'] / r['s_per_frame_alone']:6.2f}")  # fmt: skip
    ratios = [r["ratio"] for r in rows]
    # the pair's time together against both tracked alone, frame loops only
    pairs_x = []
    for pair in dict.fromkeys(r["pair"] for r in rows):
        mine = [r for r in rows if r["pair"] == pair]
        together = sum(r["s_per_person_frame"] * r["frames"] for r in mine)
        alone = sum(r["s_per_frame_alone"] * r["frames"] for r in mine)
        pairs_x.append(together / alone)
        print(
            f"{pair:<12} time together / both alone: {together:.1f} s / {alone:.1f} s = {together / alone:.2f}x"
        )
    print(f"median MPJPE ratio {np.median(ratios):.2f} (max {max(ratios):.2f}; target <= 1.5), "
          f"swaps {sum(r['swaps'] for r in rows)} (target 0), median time together / alone "
          f"{np.median(pairs_x):.2f}x (target <= 1.3)")  # fmt: skip
    (root / "bench_people.json").write_text(json.dumps(rows, indent=2))
    print(f"results: {root / 'bench_people.json'}")


if __name__ == "__main__":
    main()
