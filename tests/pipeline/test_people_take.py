"""Several people in one take: two of our bodies crossing, a person entering and leaving,
nobody at all, and --max-people 1 as the single-person run."""

import json

import numpy as np
import pytest

from tracker.body import Body
from tracker.camera.rig import Rig
from tracker.cli import main
from tracker.evidence import segmenter
from tracker.io.qcsv import read_q_csv
from tracker.io.results import read_results
from tracker.io.trc import read_trc, write_trc
from tracker.pipeline.evaluation import evaluate_run
from tracker.pipeline.options import RunOptions
from tracker.pipeline.people_take import NobodyFound, track_people
from tracker.pipeline.track_take import track_take
from tracker.synth.people import SynthPerson, synthesise_people_take, write_people_take
from tracker.synth.scene import SynthOptions

#: walk along +x beside a kick turned along -x: they pass each other in frames ~12-20
CROSSING = dict(motions=["walk", "kick"], placements=[(-0.3, 0.35, 0.0), (0.25, -0.35, 146.0)])
FRAMES = 24
_HIP = list(Body.from_urdf().keypoint_names).index("Hip")
OPTIONS = RunOptions(calibrate="off", workers=1, init_up="z")  # the clips are Z-up


def _truth(take, person):
    folder = take / "people" / f"person_{person:02d}"
    return folder, Body.from_urdf(folder / "truth_body.urdf"), read_q_csv(folder / "truth_q.csv")[1]


def _inits(take, n):
    return [take / "people" / f"person_{k:02d}" / "truth.trc" for k in range(n)]


@pytest.fixture(scope="module")
def crossing(tmp_path_factory):
    """Two people crossing (5 cameras, 320 x 240), tracked together and each alone."""
    root = tmp_path_factory.mktemp("people")
    take = root / "take"
    synthesise_people_take(CROSSING["motions"], take, CROSSING["placements"], frames=FRAMES, seed=4)
    record = track_people(take, root / "out", init_trcs=_inits(take, 2), max_people=2, options=OPTIONS)
    rig = Rig.load(take / "calibration.toml")
    alone = []
    for k in range(2):
        folder, body, qs = _truth(take, k)
        single = root / f"alone{k}"
        write_people_take(single, [SynthPerson(body, qs)], rig, rate=30.0, options=SynthOptions(seed=4))
        track_take(single, root / f"alone{k}_out", init_trc=folder / "truth.trc", options=OPTIONS)
        alone.append(evaluate_run(read_results(root / f"alone{k}_out"), read_trc(folder / "truth.trc")))
    return take, root / "out", record, alone


def test_the_two_people_hide_each_other_in_at_least_two_views(crossing):
    take = crossing[0]
    meta = json.loads((take / "people" / "people.json").read_text())
    for person in meta["people"]:
        hidden = [c for c, f in person["occluded_fraction_max_per_view"].items() if f > 0.25]
        assert len(hidden) >= 2, (person["person"], person["occluded_fraction_max_per_view"])


def test_crossing_people_are_each_tracked_within_1_5x_of_alone_without_a_swap(crossing):
    take, out, record, alone = crossing
    assert [p["spans"] for p in record["people"]] == [[[0, FRAMES - 1]], [[0, FRAMES - 1]]]
    truths = [read_trc(take / "people" / f"person_{k:02d}" / "truth.trc") for k in range(2)]
    for k in range(2):
        res = read_results(out / f"person_{k:02d}")
        ev = evaluate_run(res, truths[k])
        # measured: 5.8 vs 5.1 mm (walk), 14.3 vs 12.4 mm (kick)
        assert ev.mpjpe_mm <= 1.5 * alone[k].mpjpe_mm, (k, ev.mpjpe_mm, alone[k].mpjpe_mm)
        # no swap: every frame's keypoints are nearer this person's truth than the other's
        own = np.linalg.norm(res.keypoints - truths[k].points, axis=2).mean(axis=1)
        other = np.linalg.norm(res.keypoints - truths[1 - k].points, axis=2).mean(axis=1)
        assert np.all(own < other), np.flatnonzero(own >= other)


def test_every_person_folder_holds_the_single_person_files_and_the_exports(crossing):
    _, out, record, _ = crossing
    for k in range(2):
        folder = out / f"person_{k:02d}"
        for name in ("q.csv", "frames.csv", "keypoints.trc", "summary.json", "body.urdf", "calibration.toml",
                     "markers.trc", "markers.c3d", "motion.mot", "motion.bvh"):  # fmt: skip
            assert (folder / name).is_file(), name
        assert len(read_q_csv(folder / "q.csv")[1]) == FRAMES
        assert (out / record["people"][k]["pose2sim_trc"]).is_file()
    saved = json.loads((out / "people.json").read_text())
    assert saved == json.loads(json.dumps(record))
    assert all(p["association"]["median_rms_px"] < 2 for p in saved["people"])


def test_a_person_entering_at_10_and_leaving_at_30_is_tracked_in_those_frames(tmp_path):
    take = tmp_path / "take"
    synthesise_people_take(CROSSING["motions"], take, CROSSING["placements"], frames=32, size=(240, 180),
                           windows=[None, (10, 30)], seed=5)  # fmt: skip
    views = json.loads((take / "people" / "people.json").read_text())["people"][1]["views_per_frame"]
    visible = [f for f, n in enumerate(views) if n >= 2]
    assert visible == list(range(10, 30))
    record = track_people(take, tmp_path / "out", init_trcs=_inits(take, 2), max_people=2, options=OPTIONS)
    entering = record["people"][1]
    assert entering["spans"] == [[10, 29]] and entering["frames"] == 20
    assert record["people"][0]["spans"] == [[0, 31]]
    assert read_results(tmp_path / "out" / "person_01").frames.tolist() == list(range(10, 30))


def test_a_person_who_leaves_and_comes_back_keeps_its_number_and_folder(crossing, tmp_path):
    take = crossing[0]
    rig = Rig.load(take / "calibration.toml")
    people = []
    for k in range(2):
        _, body, qs = _truth(take, k)
        present = np.ones(FRAMES, bool)
        if k == 1:
            present[8:14] = False  # out of the scene for 6 frames
        people.append(SynthPerson(body, qs, present))
    gap = tmp_path / "gap"
    write_people_take(gap, people, rig, rate=30.0, options=SynthOptions(seed=4))
    record = track_people(gap, tmp_path / "out", init_trcs=_inits(gap, 2), max_people=2, options=OPTIONS)
    back = record["people"][1]
    assert back["spans"] == [[0, 7], [14, FRAMES - 1]] and back["folder"] == "person_01"
    assert read_results(tmp_path / "out" / "person_01").frames.tolist() == [*range(8), *range(14, FRAMES)]
    # it comes back where its own motion took it: the pelvis moved on, within a walk's reach
    (jump,) = back["association"]["gap_root_jump_m"]
    assert 0 < jump < 1.0


@pytest.mark.skipif(not segmenter.available(), reason='needs the segmenter: pip install -e ".[video]"')
def test_without_start_files_the_people_are_found_numbered_and_kept_apart(crossing, tmp_path):
    take = crossing[0]
    record = track_people(take, tmp_path / "out", init_trcs=[], max_people=2, options=OPTIONS)
    assert [(p["start"], p["spans"]) for p in record["people"]] == [("detected", [[0, FRAMES - 1]])] * 2
    truths = [read_trc(take / "people" / f"person_{k:02d}" / "truth.trc").points for k in range(2)]
    matched = []
    for p in record["people"]:
        res = read_results(tmp_path / "out" / p["folder"])
        dist = [np.linalg.norm(res.keypoints - t, axis=2).mean(axis=1) for t in truths]
        own = int(np.argmin([d.mean() for d in dist]))
        assert np.all(dist[own] < dist[1 - own])  # the same person in every frame: no swap
        # on that person: its pelvis within 0.15 m (measured 30-80 mm); the whole pose is not
        # asserted: a start from one frame's detections can fold a limb the silhouettes do not
        # tell (measured 67 to 330 mm mean keypoint error, by the detector's run)
        hip = res.keypoints[:, _HIP]
        assert np.median(np.linalg.norm(hip - truths[own][:, _HIP], axis=1)) < 0.15
        matched.append(own)
        assert p["association"]["triangulation_error_px"][0] < 5
    assert sorted(matched) == [0, 1]


def test_a_take_where_nobody_is_visible_ends_with_a_clear_message(tmp_path, capsys):
    body = Body.from_urdf()
    qs = np.stack([body.neutral()] * 3)
    take = tmp_path / "empty"
    write_people_take(
        take, [SynthPerson(body, qs, present=np.zeros(3, bool))], Rig.ring(3, (160, 120)), rate=30.0
    )
    trc = tmp_path / "standing.trc"  # a start pose for someone the images never show
    write_trc(trc, body.keypoint_names, np.stack([body.keypoints(q) for q in qs]), 30.0)
    with pytest.raises(NobodyFound, match="nobody found"):
        track_people(take, tmp_path / "api", init_trcs=[trc], max_people=2, options=OPTIONS)
    code = main(["track", str(take), "--max-people", "2", "--init", str(trc), "--init-up", "z",
                 "--out", str(tmp_path / "o"), "--quiet"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "nobody found" in err and "Traceback" not in err
    assert not (tmp_path / "o" / "people.json").exists()


def test_max_people_1_writes_what_the_default_run_writes(tmp_path):
    take = tmp_path / "take"
    synthesise_people_take(["walk"], take, [(0.0, 0.0, 0.0)], cameras=3, size=(160, 120), frames=3)
    init = str(take / "truth.trc")
    common = ["track", str(take), "--init", init, "--no-calibrate", "--quiet", "--workers", "1"]
    assert main([*common, "--out", str(tmp_path / "default")]) == 0
    assert main([*common, "--max-people", "1", "--out", str(tmp_path / "one")]) == 0
    for name in ("q.csv", "keypoints.trc", "body.urdf", "calibration.toml"):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "default" / name).read_bytes(), name
    assert not (tmp_path / "one" / "people.json").exists()
