"""Flags judged against the take's own floor: the limits' rule, and on a realistic mesh (a body
not made of our cones) a good track that the absolute thresholds flag on most frames."""

from __future__ import annotations

import json
import warnings
from dataclasses import replace

import numpy as np
import pytest

from tracker.cli import main
from tracker.errors import OptionError
from tracker.io.results import FrameRecord
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import track_take
from tracker.track.floor import FloorOptions, TakeFloor, judge, whole_take_mismatch


def test_the_limit_is_the_absolute_threshold_under_a_low_floor_and_follows_a_high_one():
    floor = TakeFloor(FloorOptions(k=4.0, spread_min=0.1, min_frames=5))
    assert floor.limit("unexplained", 0.10, 0.02) == 0.10  # warm-up: 2 x 0.02 < 0.10
    for v in (0.02, 0.03, 0.025, 0.02, 0.03):
        floor.add("unexplained", v)
    assert floor.limit("unexplained", 0.10) == 0.10
    high = TakeFloor(FloorOptions(k=4.0, spread_min=0.1, min_frames=5))
    assert high.limit("disagreement", 0.03, 0.12) == pytest.approx(0.24)  # warm-up: 2 x its own
    values = [0.11, 0.12, 0.13, 0.12, 0.12, 0.11, 0.13]
    for v in values:
        high.add("disagreement", v)
    med = float(np.median(values))
    mad = float(np.median(np.abs(np.array(values) - med)))
    assert high.limit("disagreement", 0.03) == pytest.approx(med + 4 * max(1.4826 * mad, 0.1 * med))
    for _ in range(60):
        high.add("disagreement", 0.9)
    assert high.limit("disagreement", 0.03) == 0.6  # the ceiling


def test_judge_keeps_a_flag_only_above_the_floor_and_nan_is_no_value():
    floor = TakeFloor()
    for _ in range(10):
        floor.add("unexplained", 0.2)
        floor.add("disagreement", 0.1)
    floor.add("disagreement", float("nan"))
    kept, (u_limit, d_limit) = judge(floor, ["unexplained", "mismatch", "jump"], 0.21, 0.10, 0.11, 0.03)
    assert kept == ["jump"] and u_limit > 0.21 and d_limit > 0.11
    kept, _ = judge(floor, ["unexplained", "mismatch"], 0.5, 0.10, 0.3, 0.03)
    assert kept == ["unexplained", "mismatch"]
    with pytest.raises(OptionError, match="FloorOptions.k"):
        FloorOptions(k=-1.0)


def test_a_whole_take_mismatch_is_one_summary_entry():
    good = [FrameRecord(unexplained=0.04, disagreement=0.01) for _ in range(9)]
    assert whole_take_mismatch(good, 0.10, 0.03) is None
    far = [FrameRecord(unexplained=0.15, disagreement=0.06) for _ in range(9)]
    got = whole_take_mismatch(far, 0.10, 0.03)
    assert got["median_disagreement"] == 0.06 and "tracker calibrate" in got["advice"]


def test_a_good_track_of_a_mesh_body_is_not_flagged_frame_after_frame(tmp_path, capsys):
    take = tmp_path / "take"
    assert main(["synth", "--mesh", "walk_female_shirt", "--out", str(take), "--cameras", "4",
                 "--size", "320x240", "--frames", "12", "--quiet"]) == 0  # fmt: skip
    absolute = RunOptions(calibrate="off")
    absolute = replace(absolute, tracker=replace(absolute.tracker, floor=None))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        before = track_take(take, tmp_path / "absolute", init_trc=take / "truth.trc", options=absolute)
    assert before["flagged_frames"] >= 6  # the absolute thresholds: most frames
    capsys.readouterr()
    assert main(["track", str(take), "--init", str(take / "truth.trc"), "--out", str(tmp_path / "r")]) == 0
    text = capsys.readouterr().out
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["flagged_frames"] <= 1, summary["flag_counts"]
    assert "model_mismatch" in summary and "model mismatch over the whole take" in text
    rows = (tmp_path / "r" / "frames.csv").read_text().splitlines()
    header = rows[0].split(",")
    assert {"unexplained", "unexplained_limit", "disagreement_limit"} <= set(header)
