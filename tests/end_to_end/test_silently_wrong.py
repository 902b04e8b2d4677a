"""Silently wrong results (issue 27, section 2): a Y-up TRC read as Z-up, a ``next:`` line that
drops the start, a looped synthetic subject walking out of the ring, and a camera that lacks its
last frame. One group of tests per item, in the issue's order. Takes are tiny (3 cameras of
160x120, 4 frames)."""

from __future__ import annotations

import json
import shutil
import warnings

import numpy as np
import pytest

from tracker.body import Body
from tracker.camera import Camera
from tracker.camera.rig import Rig
from tracker.cli import main
from tracker.errors import ImageReadError
from tracker.ik.start import initial_pose_from_trc
from tracker.io.frames import TakeFrames
from tracker.io.qcsv import read_q_csv
from tracker.io.trc import read_trc, trc_vertical, write_trc
from tracker.synth.clip import centred, loop_clip, shipped_clip, synthesise_take

SIZE = (160, 120)
FRAMES = 4


@pytest.fixture(scope="module")
def clean_take(tmp_path_factory):
    out = tmp_path_factory.mktemp("take") / "take"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        synthesise_take(shipped_clip("walk"), out, cameras=3, size=SIZE, frames=FRAMES, seed=3)
    return out


@pytest.fixture(scope="module")
def exported(clean_take, tmp_path_factory):
    """A result of the take and its markers exported Y-up (the default) and Z-up."""
    folder = tmp_path_factory.mktemp("exported")
    result = folder / "result"
    args = [
        "track",
        str(clean_take),
        "--init",
        str(clean_take / "truth.trc"),
        "--out",
        str(result),
        "--quiet",
    ]
    assert main(args) == 0
    assert main(["export", str(result), "--format", "trc", "--out", str(folder / "init_y.trc")]) == 0
    assert (
        main(["export", str(result), "--format", "trc", "--up", "z", "--out", str(folder / "init_z.trc")])
        == 0
    )
    return result, folder / "init_y.trc", folder / "init_z.trc"


def _q0(result) -> np.ndarray:
    return read_q_csv(result / "q.csv")[1][0]


# 1. A Y-up TRC as --init ------------------------------------------------------------------------
def test_an_exported_y_up_trc_gives_the_start_pose_of_the_z_up_one(exported):
    _, y_up, z_up = exported
    assert read_trc(y_up).marker("Head")[0, 1] > 1.0  # the file really is Y-up: head high on Y
    body_z, q_z = initial_pose_from_trc(Body.from_urdf(), z_up)
    body_y, q_y = initial_pose_from_trc(Body.from_urdf(), y_up)
    # the same numbers, permuted: the same IK to rounding (1 um and 1e-6 rad is far below it)
    assert np.allclose(q_y, q_z, atol=1e-6), np.abs(q_y - q_z).max()
    assert np.allclose(body_y.keypoints(q_y), body_z.keypoints(q_z), atol=1e-6)


def test_track_with_a_y_up_init_names_the_axis_and_tracks_as_from_the_z_up_one(
    clean_take, exported, tmp_path, capsys
):
    _, y_up, z_up = exported
    runs = {}
    for name, path in (("y", y_up), ("z", z_up)):
        out = tmp_path / name
        assert (
            main(
                ["track", str(clean_take), "--init", str(path), "--out", str(out), "--frames", "1", "--quiet"]
            )
            == 0
        )
        runs[name] = (_q0(out), capsys.readouterr().out)
    assert f"track: {y_up}: vertical axis +Y (head above ankles), converted to Z-up" in runs["y"][1]
    assert f"track: {z_up}: vertical axis +Z (head above ankles)" in runs["z"][1]
    assert np.allclose(runs["y"][0], runs["z"][0], atol=1e-6)
    assert json.loads((tmp_path / "y" / "run.json").read_text())["options"]["init_up"] == "y"


def test_init_up_z_on_a_y_up_file_is_honoured_with_a_warning(clean_take, exported, tmp_path, capsys):
    _, y_up, z_up = exported
    _, q_z = initial_pose_from_trc(Body.from_urdf(), z_up)
    _, q_forced = initial_pose_from_trc(Body.from_urdf(), y_up, up="z")
    # the old reading: the pelvis where the file's Y (up) says, metres away from the true one
    assert np.linalg.norm(q_forced[:3] - q_z[:3]) > 0.5
    out = tmp_path / "forced"
    with pytest.warns(UserWarning, match=r"read as Z-up as --init-up z says, but its markers say .* \+Y"):
        args = ["track", str(clean_take), "--init", str(y_up), "--init-up", "z", "--out", str(out), "--frames", "1",
                "--quiet"]  # fmt: skip
        assert main(args) == 0
    assert json.loads((out / "run.json").read_text())["options"]["init_up"] == "z"
    assert np.linalg.norm(_q0(out)[:3] - q_z[:3]) > 0.5  # honoured: the wrong start, as asked


def test_a_file_whose_markers_cannot_tell_is_read_z_up_with_a_warning(tmp_path):
    path = tmp_path / "one.trc"
    points = np.array([[[0.1, 0.2, 0.9]], [[0.2, 0.2, 0.9]]])
    write_trc(path, ["Hip"], points, 30.0)
    with pytest.warns(
        UserWarning, match=r"one\.trc: cannot tell the vertical axis .* read as Z-up; up='y'\|'z'"
    ):
        trc = read_trc(path, up="auto")
    np.testing.assert_array_equal(trc.points, points)
    with pytest.warns(UserWarning, match="--init-up y|z forces it"):
        vertical = trc_vertical(path, "auto", "--init-up")
    assert vertical.up == "z" and vertical.axis is None and vertical.message is None


def test_eval_and_synth_read_a_y_up_trc_too(clean_take, exported, tmp_path, capsys):
    result, _, _ = exported
    truth = read_trc(clean_take / "truth.trc")
    y_truth = tmp_path / "truth_y.trc"
    write_trc(y_truth, truth.names, truth.points, truth.rate, up="y")
    scores = []
    for path in (clean_take / "truth.trc", y_truth):
        assert main(["eval", str(result), "--truth", str(path), "--no-plots"]) == 0
        out = capsys.readouterr().out
        scores.append(next(line for line in out.splitlines() if line.startswith("MPJPE")))
    assert "vertical axis +Y (head above ankles), converted to Z-up" in out
    assert scores[0] == scores[1]
    walk = read_trc(shipped_clip("walk"))
    y_walk = tmp_path / "walk_y.trc"
    write_trc(y_walk, walk.names, walk.points, walk.rate, up="y")
    assert np.allclose(read_trc(y_walk, up="auto").points, walk.points, atol=1e-9)
    take = tmp_path / "synth"
    args = ["synth", "--motion", str(y_walk), "--cameras", "2", "--size", "80x60", "--frames", "2", "--out",
            str(take), "--quiet"]  # fmt: skip
    assert main(args) == 0
    assert "walk_y.trc: vertical axis +Y (head above ankles), converted to Z-up" in capsys.readouterr().out
    assert np.allclose(read_trc(take / "truth.trc").marker("Head")[:, 2], 1.6, atol=0.15)  # upright


# 2. calibrate's next: line and the automatic start -----------------------------------------------
def test_calibrate_next_line_carries_the_start_over(clean_take, tmp_path, capsys):
    urdf = tmp_path / "subject.urdf"
    init = clean_take / "truth.trc"
    args = ["calibrate", str(clean_take), "--init", str(init), "--out", str(urdf), "--frames", "0,2",
            "--cameras", "cam0,cam2"]  # fmt: skip
    assert main(args) == 0
    out = capsys.readouterr().out
    line = next(line for line in out.splitlines() if "next: " in line)
    command = line.split("next: ", 1)[1]
    assert command == (
        f"tracker track {clean_take} --body {urdf} --init {init} --cameras cam0,cam2 --out result/"
    )
    assert "automatic start" not in out


def _auto_start_from_truth(monkeypatch, take):
    """The automatic start without the segmenter: IK of the take's truth (what the start gives
    on a synthetic take, cheaply)."""
    import tracker.pipeline.track_take as track_take

    def auto_start(take_dir, rig, body, options, n_frames, models=None):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            start_body, q0 = initial_pose_from_trc(body or Body.from_urdf(), take / "truth.trc")
        return start_body, q0, None

    monkeypatch.setattr(track_take, "_auto_start", auto_start)
    monkeypatch.setattr(track_take, "segmenter_models", lambda options, names: (None, None))


def test_track_and_calibrate_say_when_the_automatic_start_is_used(clean_take, tmp_path, capsys, monkeypatch):
    _auto_start_from_truth(monkeypatch, clean_take)
    out = tmp_path / "auto"
    assert (
        main(["track", str(clean_take), "--out", str(out), "--frames", "1", "--no-calibrate", "--quiet"]) == 0
    )
    said = capsys.readouterr().out
    assert [line for line in said.splitlines() if "automatic start" in line] == [
        "track: start pose: the automatic start (no --init or --init-q: 2-D keypoints of the first "
        "frames triangulated, then IK)"
    ]
    args = ["calibrate", str(clean_take), "--out", str(tmp_path / "s.urdf"), "--frames", "0,1",
            "--subject-near", "0,0,1"]  # fmt: skip
    assert main(args) == 0
    said = capsys.readouterr().out
    assert sum("calibrate: start pose: the automatic start" in line for line in said.splitlines()) == 1
    assert said.rstrip().endswith("--subject-near 0,0,1 --out result/")
    args = ["track", str(clean_take), "--init", str(clean_take / "truth.trc"), "--out", str(tmp_path / "given"),
            "--frames", "1", "--quiet"]  # fmt: skip
    assert main(args) == 0
    assert "automatic start" not in capsys.readouterr().out


# 3. synth --loop, the frame count, the cameras -----------------------------------------------------
def test_a_long_loop_stays_inside_the_ring_and_its_seams_stay_smooth():
    walk = read_trc(shipped_clip("walk"))
    radius = 4.0  # Rig.ring's
    looped = centred(loop_clip(walk, 10)).marker("Hip")
    carried = centred(loop_clip(walk, 10, carry_root=True)).marker("Hip")
    assert np.abs(carried[:, :2]).max() > radius  # the old loop: out of the ring (x -6.2..6.2)
    assert np.abs(looped[:, :2]).max() < 0.25 * radius
    assert len(looped) == 39 + 9 * 38
    # every repeat starts where the first did, and no frame jumps more than the clip's own steps
    assert np.abs(looped[38::38, :2] - looped[0, :2]).max() < 1e-9
    step, clip_step = np.diff(looped, axis=0), np.diff(walk.marker("Hip"), axis=0)
    assert np.abs(step[:, 2]).max() <= np.abs(clip_step[:, 2]).max() + 1e-9  # the height as it was
    assert np.linalg.norm(step, axis=1).max() <= np.linalg.norm(clip_step, axis=1).max()


def test_synth_says_why_it_wrote_fewer_frames_and_keeps_the_loop_in_place(tmp_path, capsys):
    walk = read_trc(shipped_clip("walk"))
    short = tmp_path / "stride.trc"
    write_trc(short, walk.names, walk.points[:8], walk.rate)
    take = tmp_path / "take"
    args = ["synth", "--motion", str(short), "--loop", "3", "--frames", "30", "--cameras", "2", "--size", "80x60",
            "--out", str(take), "--quiet"]  # fmt: skip
    assert main(args) == 0
    out = capsys.readouterr().out
    assert (
        "synth: 30 frames asked, but --loop 3 of stride.trc's 8 frames makes 22 (8 + 2 x 7: each repeat "
        "drops its first frame, the previous repeat's last pose): wrote 22; --loop 5 gives 36, cut to 30 "
        "by --frames"
    ) in out
    assert "wrote 22 frames" in out
    hip = read_trc(take / "truth.trc").marker("Hip")
    assert len(hip) == 22
    # each repeat starts in place (truth.trc is the IK's body: its residuals are a few mm at most)
    assert np.abs(hip[7::7, :2] - hip[0, :2]).max() < 2e-3
    assert main(["synth", "--motion", "walk", "--frames", "45", "--cameras", "2", "--size", "80x60", "--out",
                 str(tmp_path / "t2"), "--quiet"]) == 0  # fmt: skip
    assert (
        "synth: 45 frames asked, but walk.trc has 39: wrote 39; --loop 2 gives 77" in capsys.readouterr().out
    )


def test_synth_refuses_one_camera_in_one_line(tmp_path, capsys):
    assert main(["synth", "--motion", "walk", "--cameras", "1", "--out", str(tmp_path / "t")]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert lines == [
        "tracker synth: error: --cameras must be an integer >= 2 (tracker track needs two views at least), got 1"
    ]
    assert not (tmp_path / "t").exists()
    rig = tmp_path / "one.toml"
    Rig(Rig.ring(2, (80, 60)).cameras[:1]).save(rig)
    assert main(["synth", "--motion", "walk", "--rig", str(rig), "--out", str(tmp_path / "t")]) == 2
    assert "--rig must be a calibration of two cameras or more" in capsys.readouterr().err


def test_synth_warns_when_fewer_than_two_views_see_the_subject(tmp_path):
    cams = (
        Camera.look_at("front", (4.0, 0.0, 1.2), (0.0, 0.0, 0.9), (80, 60), 50.0),
        Camera.look_at("away", (0.0, 4.0, 1.2), (0.0, 9.0, 0.9), (80, 60), 50.0),  # looks outward
    )
    rig = tmp_path / "rig.toml"
    Rig(cams).save(rig)
    with pytest.warns(
        UserWarning, match=r"in 2 of 2 frames fewer than 2 cameras see the whole subject .*frame 0: 1 of 2"
    ):
        info = synthesise_take(shipped_clip("walk"), tmp_path / "t", rig_path=rig, frames=2)
    assert info["frames_few_views"] == 2


# 4. A camera that lacks its last frame -------------------------------------------------------------
@pytest.fixture
def short_take(clean_take, tmp_path):
    """The take with cam1's last image missing (its masks, rendered, are all there)."""
    take = shutil.copytree(clean_take, tmp_path / "take")
    (take / "images" / "cam1" / f"{FRAMES - 1:06d}.png").unlink()
    return take


@pytest.mark.parametrize("frames", [None, FRAMES])
def test_a_camera_without_its_last_frame_is_a_missing_view_there(short_take, tmp_path, frames, recwarn):
    out = tmp_path / "result"
    args = ["track", str(short_take), "--init", str(short_take / "truth.trc"), "--out", str(out), "--quiet"]
    assert main(args + (["--frames", str(frames)] if frames else [])) == 0
    assert len(read_q_csv(out / "q.csv")[1]) == FRAMES
    rows = (out / "frames.csv").read_text().splitlines()
    header = rows[0].split(",")
    flags = [row.split(",")[header.index("flags")] for row in rows[1:]]
    assert "dropped:cam1" in flags[-1] and not any("dropped" in f for f in flags[:-1]), flags
    about = [str(w.message) for w in recwarn if "cam1" in str(w.message)]
    assert len(about) == 1, about
    assert f"camera 'cam1' has {FRAMES - 1} of the take's {FRAMES} frames" in about[0]


def test_a_camera_without_its_last_frame_reads_as_a_missing_view(short_take):
    sizes = {cam.name: cam.size for cam in Rig.load(short_take / "calibration.toml").cameras}
    with pytest.warns(UserWarning, match="camera 'cam1' has 3 of the take's 4 frames"):
        frames = TakeFrames(short_take, sizes)
    assert len(frames) == FRAMES and frames.frame_counts["cam1"] == FRAMES - 1
    got = frames.read_available(FRAMES - 1, masks=True)
    assert got.images["cam1"] is None and got.images["cam0"] is not None
    assert "frame 3 is missing: camera 'cam1' has 3 frames, the take 4" in got.problems["cam1"]
    with pytest.raises(ImageReadError, match="camera 'cam1' has 3 frames"):
        frames.read(FRAMES - 1)
    frames.close()
