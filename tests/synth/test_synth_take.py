"""The take folder: a synthetic take written and read back is identical; malformed folders raise
typed errors that name the file."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from tracker.errors import (
    CalibrationError,
    EvidenceError,
    FormatError,
    FrameCountMismatch,
    ImageReadError,
    ImageSizeMismatch,
)
from tracker.io.qcsv import q_names, read_q_csv, write_q_csv
from tracker.io.take import open_take, read_take
from tracker.io.trc import read_trc
from tracker.synth.raycast import PosedCones
from tracker.synth.render import render
from tracker.synth.scene import Scene, SynthOptions
from tracker.synth.writer import write_synthetic_take

OPTIONS = SynthOptions(noise_sigma=3.0, clutter=3, illumination=0.1, background_frames=2, seed=11)


@pytest.fixture(scope="module")
def qs(body):
    rng = np.random.default_rng(0)
    q0 = body.neutral()
    return np.array([body.clip(q0 + np.r_[np.zeros(7), rng.normal(0, 0.15, body.nq - 7)]) for _ in range(3)])


@pytest.fixture(scope="module")
def written(tmp_path_factory, body, qs, rig):
    out = tmp_path_factory.mktemp("takes") / "take"
    calls = []
    take = write_synthetic_take(
        out, body, qs, rig, rate=25.0, options=OPTIONS, progress=lambda i, n: calls.append((i, n))
    )
    return out, take, calls


def copy_take(written, tmp_path):
    dst = tmp_path / "take"
    shutil.copytree(written[0], dst)
    return dst


def test_synthetic_take_has_the_documented_layout(written, rig):
    out, _, calls = written
    assert (out / "calibration.toml").is_file() and (out / "take.json").is_file()
    assert (out / "truth.trc").is_file() and (out / "truth_q.csv").is_file()
    for cam in rig.names:
        assert sorted(p.name for p in (out / "images" / cam).iterdir()) == [
            "000000.png",
            "000001.png",
            "000002.png",
        ]
        assert sorted(p.name for p in (out / "masks" / cam).iterdir()) == [
            "000000.png",
            "000001.png",
            "000002.png",
        ]
        assert sorted(p.name for p in (out / "background" / cam).iterdir()) == ["000000.png", "000001.png"]
    assert calls == [(1, 3), (2, 3), (3, 3)]
    meta = json.loads((out / "take.json").read_text())
    assert meta["n_frames"] == 3 and meta["rate"] == 25.0 and meta["cameras"] == list(rig.names)
    assert meta["seed"] == 11 and meta["generator"]["options"]["clutter"] == 3


def test_take_read_back_is_identical_to_what_was_written(written, body, qs, rig):
    out, returned, _ = written
    take = read_take(out)
    assert take.rig == rig  # calibration bit for bit (Rodrigues vectors written with repr)
    assert take.cameras == rig.names and take.n_frames == 3 and take.rate == 25.0
    assert take.has_masks and not take.videos
    # images bit-exact: the scene is deterministic, so composing again gives the written frames
    scene = Scene(rig, OPTIONS)
    for f, q in enumerate(qs):
        cones = PosedCones.of(body, q)
        for j, cam in enumerate(rig):
            r = render(body, q, cam, cones=cones)
            np.testing.assert_array_equal(take.image(cam.name, f), scene.compose(j, f, r, cones))
            np.testing.assert_array_equal(take.mask(cam.name, f), r.labels >= 0)  # masks = ray-cast labels
    for j, cam in enumerate(rig.names):
        frames = take.background_frames(cam)
        assert len(frames) == 2
        for i, frame in enumerate(frames):
            np.testing.assert_array_equal(frame, scene.background_frame(j, i))
    # truth: q exact (repr), keypoints to the 1e-10 m of the TRC's 10 decimals
    np.testing.assert_array_equal(take.truth_q, qs)
    assert take.truth_q_names == q_names(body.joint_names)
    assert take.truth_q_names[:7] == (
        "root_x",
        "root_y",
        "root_z",
        "root_qx",
        "root_qy",
        "root_qz",
        "root_qw",
    )
    assert take.truth_keypoints.names == body.keypoint_names
    expected = np.stack([body.keypoints(q) for q in qs])
    np.testing.assert_allclose(take.truth_keypoints.points, expected, rtol=0, atol=1e-10)
    assert take.truth_keypoints.rate == 25.0
    np.testing.assert_array_equal(returned.truth_q, take.truth_q)


def test_grey_take_without_masks_or_background(tmp_path, body, qs, rig):
    opts = SynthOptions(colour=False, masks=False, noise_sigma=0.0)
    take = write_synthetic_take(tmp_path / "grey", body, qs[:2], rig, rate=30, options=opts)
    assert not take.masks and not take.background and not take.has_masks
    assert take.image("cam0", 1, color=False).shape == (120, 160)
    assert not (tmp_path / "grey" / "masks").exists()


def test_given_truth_keypoints_are_written_as_truth_trc(tmp_path, body, qs, rig):
    points = np.stack([body.keypoints(q) for q in qs[:2]]) + 0.01
    take = write_synthetic_take(tmp_path / "t", body, qs[:2], rig, rate=30, truth_keypoints=points)
    np.testing.assert_allclose(take.truth_keypoints.points, points, rtol=0, atol=1e-10)
    with pytest.raises(ValueError, match="truth_keypoints"):
        write_synthetic_take(tmp_path / "u", body, qs[:2], rig, rate=30, truth_keypoints=points[:1])


def test_writer_refuses_a_non_empty_folder_unless_overwrite(tmp_path, body, qs, rig):
    out = tmp_path / "t"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(FormatError, match="not empty"):
        write_synthetic_take(out, body, qs[:1], rig, rate=30)
    write_synthetic_take(out, body, qs[:1], rig, rate=30, overwrite=True)
    take = write_synthetic_take(out, body, qs[:2], rig, rate=30, overwrite=True)
    assert take.n_frames == 2 and (out / "notes.txt").read_text() == "keep me"


def test_writer_raises_on_bad_arguments(tmp_path, body, qs, rig):
    with pytest.raises(ValueError, match="qs"):
        write_synthetic_take(tmp_path / "a", body, qs[:, :10], rig, rate=30)
    bad = qs.copy()
    bad[1, 3:7] *= 2
    with pytest.raises(ValueError, match="frame 1"):
        write_synthetic_take(tmp_path / "b", body, bad, rig, rate=30)
    with pytest.raises(ValueError, match="rate"):
        write_synthetic_take(tmp_path / "c", body, qs, rig, rate=0)


def test_missing_calibration_raises_naming_the_file(written, tmp_path):
    take = copy_take(written, tmp_path)
    (take / "calibration.toml").unlink()
    with pytest.raises(FormatError, match="calibration.toml"):
        read_take(take)


def test_malformed_calibration_raises_calibration_error(written, tmp_path):
    take = copy_take(written, tmp_path)
    (take / "calibration.toml").write_text("[cam0]\nname = 'cam0'\n")
    with pytest.raises(CalibrationError, match="calibration.toml"):
        read_take(take)


def test_missing_camera_folder_raises_naming_the_camera(written, tmp_path):
    take = copy_take(written, tmp_path)
    shutil.rmtree(take / "images" / "cam1")
    with pytest.raises(FormatError, match="'cam1'.*images/cam1/"):
        read_take(take)


def test_a_camera_that_stops_early_is_a_missing_view_where_it_has_no_frame(written, tmp_path):
    # issue 27: as a frame dropped mid-take is; its masks, complete, may outlast its frames
    take = copy_take(written, tmp_path)
    (take / "images" / "cam2" / "000002.png").unlink()
    with pytest.warns(UserWarning, match=r"camera 'cam2' has 2 of the take's 3 frames"):
        opened = open_take(take)
    with opened:
        assert opened.take.n_frames == 3 and opened.frames.frame_counts["cam2"] == 2
        available = opened.frames.read_available(2, masks=True)
        assert available.images["cam2"] is None and set(available.problems) == {"cam2"}


def test_masks_that_end_early_are_missing_views_and_shifted_masks_raise(written, tmp_path):
    # frames are counted by number (docs/formats.md): the last mask missing is one mask fewer,
    # numbered as the frames: a missing mask there; masks numbered from elsewhere do not line up
    take = copy_take(written, tmp_path)
    (take / "masks" / "cam0" / "000002.png").unlink()
    with open_take(take) as opened:
        available = opened.frames.read_available(2, masks=True)
        assert available.masks["cam0"] is None and "has 2 masks, the take 3" in available.problems["cam0"]
    (take / "masks" / "cam0" / "000000.png").rename(take / "masks" / "cam0" / "000002.png")
    with pytest.raises(FrameCountMismatch, match="masks/cam0") as info:
        read_take(take)
    assert isinstance(info.value, EvidenceError)


def test_a_gap_in_the_numbering_is_an_error_naming_the_missing_file_when_read(written, tmp_path):
    take = copy_take(written, tmp_path)
    (take / "images" / "cam1" / "000001.png").unlink()
    (take / "masks" / "cam0" / "000001.png").unlink()
    with open_take(take) as opened:
        assert opened.take.n_frames == 3  # first to last number, the same in every camera
        with pytest.raises(ImageReadError, match=r"images[/\\]cam1[/\\]000001\.png: frame 1 is missing"):
            opened.frames.read(1)
        with pytest.raises(ImageReadError, match=r"masks[/\\]cam0[/\\]000001\.png: frame 1 is missing"):
            opened.frames.read_masks(1)
        # read tolerantly (as the tracker does), the gap is a missing view of that frame
        available = opened.frames.read_available(1, masks=True)
        assert available.images["cam1"] is None and available.masks["cam0"] is None
        assert set(available.problems) == {"cam0", "cam1"} and "000001.png" in available.problems["cam1"]
        assert all(image is not None for image in opened.frames.read(2).values())


def test_take_json_disagreeing_with_the_folder_raises(written, tmp_path):
    take = copy_take(written, tmp_path)
    meta = json.loads((take / "take.json").read_text())
    (take / "take.json").write_text(json.dumps({**meta, "n_frames": 5}))
    with pytest.raises(FormatError, match="take.json.*n_frames"):
        read_take(take)
    (take / "take.json").write_text(json.dumps({**meta, "cameras": ["a", "b", "c"]}))
    with pytest.raises(FormatError, match="take.json.*cameras"):
        read_take(take)
    (take / "take.json").write_text("{not json")
    with pytest.raises(FormatError, match="take.json"):
        read_take(take)


def test_truth_files_disagreeing_with_the_frame_count_raise(written, tmp_path):
    take = copy_take(written, tmp_path)
    lines = (take / "truth_q.csv").read_text().splitlines()
    (take / "truth_q.csv").write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(FormatError, match="truth_q.csv.*2 rows"):
        read_take(take)
    (take / "truth_q.csv").write_text("\n".join(lines[:2] + [lines[2].replace(",", ",x", 1)]) + "\n")
    with pytest.raises(FormatError, match="truth_q.csv: line 3"):
        read_take(take)


def test_image_of_the_wrong_size_raises(written, tmp_path):
    take = copy_take(written, tmp_path)
    cv2.imwrite(str(take / "images" / "cam1" / "000000.png"), np.zeros((60, 80, 3), np.uint8))
    with pytest.raises(ImageSizeMismatch, match="cam1"):
        read_take(take)


def test_real_take_without_metadata_or_truth_reads(written, tmp_path):
    take = copy_take(written, tmp_path)
    for name in ("take.json", "truth.trc", "truth_q.csv"):
        (take / name).unlink()
    shutil.rmtree(take / "masks")
    t = read_take(take)
    assert t.truth_q is None and t.truth_keypoints is None and t.metadata == {}
    with pytest.warns(UserWarning, match=r"assuming 30 Hz .* --rate HZ"):
        assert t.frame_rate == (30.0, "assumed")
    assert t.n_frames == 3 and not t.masks
    with pytest.raises(EvidenceError, match="frame 3 out of range"):
        t.image("cam0", 3)
    with pytest.raises(EvidenceError, match="no camera 'camX'"):
        t.image("camX", 0)


def test_q_csv_round_trips_bit_exact(tmp_path):
    rng = np.random.default_rng(2)
    qs = rng.normal(size=(5, 4)) * 10.0 ** rng.integers(-8, 8, (5, 4))
    write_q_csv(tmp_path / "q.csv", qs, ["a", "b", "c", "d"])
    frames, back, names = read_q_csv(tmp_path / "q.csv")
    np.testing.assert_array_equal(frames, np.arange(5))
    assert names == ("a", "b", "c", "d")
    np.testing.assert_array_equal(back, qs)


def test_truth_trc_is_a_plain_trc(written, body):
    trc = read_trc(written[0] / "truth.trc")
    assert trc.names == body.keypoint_names and trc.n_frames == 3 and trc.units == "m"
