"""A take's frame rate: take.json, else --rate, else the videos' own, else 30 Hz said in a
warning; the results' times (keypoints.trc, frames.csv, q.csv) and run.json follow it."""

from __future__ import annotations

import csv
import json
import shutil
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from tracker.cli import main
from tracker.errors import FormatError, OptionError
from tracker.io.export import export_result
from tracker.io.mot import read_mot
from tracker.io.sources import list_images
from tracker.io.take import Take, open_take
from tracker.io.trc import read_trc
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import track_take
from tracker.synth.clip import shipped_clip, synthesise_take

SIZE = (160, 120)


@pytest.fixture(scope="module")
def clean_take(tmp_path_factory):
    out = tmp_path_factory.mktemp("take")
    synthesise_take(shipped_clip("walk"), out, cameras=3, size=SIZE, frames=3, seed=4)
    return out


@pytest.fixture
def bare_take(clean_take, tmp_path):
    """The take without take.json nor truth.trc (a real take's folder); its first pose in init.trc."""
    take = Path(shutil.copytree(clean_take, tmp_path / "take"))
    (take / "truth.trc").rename(tmp_path / "init.trc")
    (take / "take.json").unlink()
    return take


def as_videos(take: Path, rates: dict[str, float]) -> None:
    """Replace each camera's images/ by videos/<camera>.avi (MJPG, keeps the size) at its rate."""
    (take / "videos").mkdir()
    for name, rate in rates.items():
        files = list_images(take / "images" / name)
        writer = cv2.VideoWriter(
            str(take / "videos" / f"{name}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), rate, SIZE
        )
        assert writer.isOpened()
        for f in files:
            writer.write(cv2.imread(str(f)))
        writer.release()
        shutil.rmtree(take / "images" / name)


def result_times(out: Path) -> tuple[float, np.ndarray, np.ndarray]:
    """(keypoints.trc DataRate, its Time column, frames.csv's time column)."""
    trc = read_trc(out / "keypoints.trc")
    with open(out / "frames.csv", newline="") as f:
        times = np.array([float(row["time"]) for row in csv.DictReader(f)])
    return trc.rate, trc.times, times


def test_a_video_take_without_take_json_runs_at_the_videos_rate(bare_take, tmp_path):
    as_videos(bare_take, {"cam0": 60.0, "cam1": 60.0, "cam2": 60.0})
    out = tmp_path / "result"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the rate is stated: nothing assumed, nothing to say
        track_take(bare_take, out, init_trc=tmp_path / "init.trc", options=RunOptions(workers=1))
    rate, trc_times, csv_times = result_times(out)
    assert rate == 60.0
    np.testing.assert_allclose(trc_times, np.arange(3) / 60.0, atol=1e-6)
    np.testing.assert_allclose(csv_times, np.arange(3) / 60.0, rtol=1e-12)
    run = json.loads((out / "run.json").read_text())
    assert (run["rate"], run["rate_source"]) == (60.0, "video")
    # the exports take the result's rate
    np.testing.assert_allclose(read_mot(export_result(out, "mot")).times, np.arange(3) / 60.0, atol=1e-6)
    assert "Frame Time: 0.01666667" in export_result(out, "bvh").read_text()


def test_rate_option_gives_an_image_folder_its_rate(bare_take, tmp_path, capsys):
    out = tmp_path / "result"
    args = ["track", str(bare_take), "--init", str(tmp_path / "init.trc"), "--out", str(out)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert main([*args, "--quiet", "--workers", "1", "--rate", "25"]) == 0
    rate, trc_times, csv_times = result_times(out)
    assert rate == 25.0
    np.testing.assert_allclose(csv_times, np.arange(3) / 25.0, rtol=1e-12)
    run = json.loads((out / "run.json").read_text())
    assert (run["rate"], run["rate_source"], run["options"]["rate"]) == (25.0, "--rate", 25.0)


def test_an_image_folder_without_a_rate_warns_once_and_assumes_30_hz(bare_take, tmp_path):
    out = tmp_path / "result"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        track_take(bare_take, out, init_trc=tmp_path / "init.trc", options=RunOptions(workers=1))
    said = [str(w.message) for w in caught if "Hz" in str(w.message)]
    assert len(said) == 1 and "assuming 30 Hz" in said[0] and "--rate HZ" in said[0], said
    assert result_times(out)[0] == 30.0
    assert json.loads((out / "run.json").read_text())["rate_source"] == "assumed"


def test_videos_that_disagree_on_the_rate_raise_naming_cameras_and_rates(bare_take):
    as_videos(bare_take, {"cam0": 60.0, "cam1": 50.0, "cam2": 60.0})
    with open_take(bare_take) as opened:
        with pytest.raises(
            FormatError, match=r"disagree on the frame rate \(cam0 60 Hz, cam1 50 Hz, cam2 60 Hz\).*--rate"
        ):
            opened.take.frame_rate  # noqa: B018 -- decided on first use


def test_the_rate_option_overrides_the_videos(bare_take):
    as_videos(bare_take, {"cam0": 60.0, "cam1": 50.0, "cam2": 60.0})
    with open_take(bare_take, rate=48) as opened:
        assert opened.take.frame_rate == (48.0, "--rate")


def test_take_json_and_a_different_rate_option_are_an_error(clean_take):
    stated = json.loads((clean_take / "take.json").read_text())["rate"]  # the walk clip's 30.0012
    with pytest.raises(FormatError, match=rf"take\.json: rate = {stated:g} Hz, but --rate 60 was given"):
        open_take(clean_take, rate=60)
    with open_take(clean_take, rate=stated) as opened:  # the same rate: no conflict
        assert opened.take.frame_rate == (stated, "take.json")


@pytest.mark.parametrize("bad", [0, -5.0, float("nan"), float("inf"), True, "60"])
def test_a_rate_option_that_is_not_a_positive_number_is_refused(bad):
    with pytest.raises(OptionError, match="RunOptions.rate"):
        RunOptions(rate=bad)


def _take(clean_take, **fields) -> Take:
    with open_take(clean_take) as opened:
        rig = opened.take.rig
    videos = {n: Path(f"{n}.mp4") for n in rig.names}
    return Take(path=Path("t"), rig=rig, n_frames=3, videos=videos, **fields)


def test_videos_within_the_tolerance_take_the_first_cameras_rate(clean_take):
    take = _take(clean_take, video_rates={"cam0": 59.94, "cam1": 60.0, "cam2": 60.0})
    assert take.frame_rate == (59.94, "video")


def test_a_video_that_states_no_rate_is_named(clean_take):
    take = _take(clean_take, video_rates={"cam0": None, "cam1": 60.0, "cam2": 60.0})
    with pytest.warns(UserWarning, match=r"cam0 \(cam0\.mp4\) state no frame rate: using 60 Hz"):
        assert take.frame_rate == (60.0, "video")
    silent = _take(clean_take, video_rates={"cam0": None, "cam1": None, "cam2": None})
    with pytest.warns(UserWarning, match=r"cam0 \(cam0\.mp4\), cam1 .* state no frame rate: assuming 30 Hz"):
        assert silent.frame_rate == (30.0, "assumed")


def test_take_json_comes_before_the_videos(clean_take):
    take = _take(clean_take, metadata={"rate": 100.0}, video_rates={"cam0": 60.0, "cam1": 60.0, "cam2": 60.0})
    assert take.frame_rate == (100.0, "take.json")
