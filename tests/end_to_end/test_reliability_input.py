"""Bad input through the command line: every fault is a one-line message naming the file and
the field (camera, marker, frame, link), and exit status 2; never a traceback."""

from __future__ import annotations

import re
import shutil
from importlib import resources

import cv2
import numpy as np
import pytest

from tracker.cli import main
from tracker.io.trc import read_trc, write_trc
from tracker.synth.clip import shipped_clip, synthesise_take

SIZE = (240, 180)


@pytest.fixture(scope="module")
def clean_take(tmp_path_factory):
    out = tmp_path_factory.mktemp("take")
    synthesise_take(shipped_clip("walk"), out, cameras=4, size=SIZE, frames=3, seed=2)
    return out


@pytest.fixture
def take(clean_take, tmp_path):
    return shutil.copytree(clean_take, tmp_path / "take")


def _track(take, capsys, *extra, init=None):
    args = ["track", str(take), "--out", str(take.parent / "result"), "--quiet", "--workers", "1"]
    args += ["--init", str(init or take / "truth.trc"), *extra]
    status = main(args)
    captured = capsys.readouterr()
    return status, captured.err


def _one_line_error(status, err) -> str:
    assert status == 2
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("tracker ") and ": error: " in lines[0], err
    assert "Traceback" not in err
    return lines[0]


def _trc_with(take, path, change):
    """Write a copy of the take's truth.trc changed by ``change(names, points) -> (names, points)``."""
    trc = read_trc(take / "truth.trc")
    names, points = change(list(trc.names), np.array(trc.points))
    write_trc(path, names, points, trc.rate)
    return path


# --- images and videos ---------------------------------------------------------------------


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty"])
def test_a_corrupt_first_frame_names_the_file(take, capsys, damage):
    path = take / "images" / "cam1" / "000000.png"
    data = path.read_bytes()
    path.write_bytes(
        {"garbage": b"GIF89a nonsense", "truncated": data[: len(data) // 4], "empty": b""}[damage]
    )
    line = _one_line_error(*_track(take, capsys))
    assert re.search(r"cam1[/\\]000000\.png: not a decodable image", line)


def test_a_video_that_cannot_be_opened_names_the_file(take, capsys):
    shutil.rmtree(take / "images" / "cam3")
    (take / "videos").mkdir()
    (take / "videos" / "cam3.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42 cut short")
    line = _one_line_error(*_track(take, capsys))
    assert "cam3.mp4" in line and "video" in line


def test_a_calibration_whose_cameras_are_not_the_folders_names_both(take, capsys):
    (take / "images" / "cam2").rename(take / "images" / "side")
    line = _one_line_error(*_track(take, capsys))
    assert "camera 'cam2'" in line and "side" in line  # the calibration's name and what is there


def test_an_image_size_other_than_the_calibration_names_camera_file_and_sizes(take, capsys):
    cv2.imwrite(str(take / "images" / "cam0" / "000000.png"), np.zeros((120, 160, 3), np.uint8))
    line = _one_line_error(*_track(take, capsys))
    assert "camera 'cam0'" in line and "000000.png" in line and "160x120" in line and "240x180" in line


def test_a_calibration_missing_a_field_names_camera_and_field(take, capsys):
    calib = take / "calibration.toml"
    text = calib.read_text()
    calib.write_text(re.sub(r"\nmatrix = [^\n]*", "", text, count=1))
    line = _one_line_error(*_track(take, capsys))
    assert "calibration.toml" in line and "'matrix'" in line


# --- the initial pose -------------------------------------------------------------------------


def _dropping(*markers):
    def drop(names, points):
        keep = [i for i, n in enumerate(names) if n not in markers]
        return [names[i] for i in keep], points[:, keep]

    return drop


def test_an_init_trc_without_some_body_markers_warns_naming_them_and_tracking_goes_on(take, capsys, tmp_path):
    init = _trc_with(take, tmp_path / "partial.trc", _dropping("Neck", "Head"))
    with pytest.warns(UserWarning, match=r"partial\.trc: no marker for the body keypoint\(s\) Neck, Head"):
        status, _ = _track(take, capsys, init=init)
    assert status == 0


def test_an_init_trc_without_a_pelvis_marker_names_it(take, capsys, tmp_path):
    init = _trc_with(take, tmp_path / "partial.trc", _dropping("RHip"))
    line = _one_line_error(*_track(take, capsys, init=init))
    assert "partial.trc" in line and "lacks required marker(s) RHip" in line


def test_nan_markers_in_the_init_frame_warn_naming_marker_and_frame_and_tracking_goes_on(
    take, capsys, tmp_path
):
    """Choice: a NaN (blank) marker at the initial frame is an occlusion, not a wrong file; the
    pose is fitted without it and a warning says so."""

    def hide(names, points):
        points[0, names.index("RWrist")] = np.nan
        return names, points

    init = _trc_with(take, tmp_path / "occluded.trc", hide)
    with pytest.warns(UserWarning, match=r"occluded\.trc: frame 0 \(Frame# 1\): no position for RWrist"):
        status, _ = _track(take, capsys, init=init)
    assert status == 0


def test_nan_pelvis_markers_in_the_init_frame_are_an_error(take, capsys, tmp_path):
    def hide(names, points):
        points[0, names.index("RHip")] = np.nan
        points[0, names.index("LHip")] = np.nan
        return names, points

    init = _trc_with(take, tmp_path / "nopelvis.trc", hide)
    line = _one_line_error(*_track(take, capsys, init=init))  # the error alone says it: no warning first
    assert "nopelvis.trc: frame 0 (Frame# 1): no position for the pelvis marker(s) RHip, LHip" in line


def test_an_infinite_trc_coordinate_names_marker_and_frame(take, capsys, tmp_path):
    path = tmp_path / "inf.trc"
    _trc_with(take, path, lambda n, p: (n, p))
    lines = path.read_text().split("\n")
    cells = lines[7].split("\t")  # the second data row (5 header lines and a blank line first)
    cells[2 + 3 * 4] = "inf"  # marker 5's X
    lines[7] = "\t".join(cells)
    path.write_text("\n".join(lines))
    line = _one_line_error(*_track(take, capsys, init=path))
    marker = read_trc(take / "truth.trc").names[4]
    assert "inf.trc: frame 1 (Frame# 2)" in line and repr(marker) in line and "infinite" in line


def test_an_init_q_with_nan_names_the_line(take, capsys, tmp_path):
    init_q = tmp_path / "q0.csv"
    text = (take / "truth_q.csv").read_text().split("\n")
    cells = text[1].split(",")
    cells[9] = "nan"
    text[1] = ",".join(cells)
    init_q.write_text("\n".join(text))
    status = main(["track", str(take), "--out", str(tmp_path / "r"), "--quiet", "--init-q", str(init_q)])
    line = _one_line_error(status, capsys.readouterr().err)
    assert "q0.csv" in line and "line 2" in line


def test_resume_with_nothing_to_resume_and_no_init_runs_the_automatic_start(
    take, capsys, tmp_path, monkeypatch
):
    """--resume with nothing to resume starts from frame 0 as a plain run would: with the
    automatic start, here without the segmenter, whose own one-line error says what to pass."""
    import tracker.pipeline.track_take as track_take_module
    from tracker.evidence import segmenter

    monkeypatch.setattr(segmenter, "available", lambda: False)
    monkeypatch.setattr(track_take_module, "segmenter_models", lambda *a: (None, None))
    with pytest.warns(UserWarning, match="nothing to resume.*automatic start"):
        status = main(["track", str(take), "--out", str(tmp_path / "empty"), "--resume", "--quiet"])
    line = _one_line_error(status, capsys.readouterr().err)
    assert "automatic start" in line and "--init" in line and "nothing to resume" not in line


# --- the body model ---------------------------------------------------------------------------


def _urdf_text() -> str:
    return resources.files("tracker.model_data").joinpath("humanoid.urdf").read_text()


def test_a_urdf_body_part_without_a_cone_names_the_link(take, capsys, tmp_path):
    xml = _urdf_text()
    cone = re.search(r"<link name=\"(\w+)\">\s*(<tracker:cone [^>]*/>)", xml)
    bad = tmp_path / "nocone.urdf"
    bad.write_text(xml.replace(cone.group(2), "", 1))
    for argv in (["body", "--urdf", str(bad)], None):
        if argv is None:
            status, err = _track(take, capsys, "--urdf", str(bad))
        else:
            status, err = main(argv), capsys.readouterr().err
        line = _one_line_error(status, err)
        assert "nocone.urdf" in line and f"link {cone.group(1)!r}" in line and "cone" in line


def test_a_urdf_joint_without_limits_names_the_joint(take, capsys, tmp_path):
    xml = _urdf_text()
    joint = re.search(
        r"<joint name=\"(\w+)\" type=\"revolute\">(?:(?!</joint>).)*?(<limit [^>]*/>)", xml, re.S
    )
    bad = tmp_path / "nolimit.urdf"
    bad.write_text(xml.replace(joint.group(2), "", 1))
    status, err = _track(take, capsys, "--urdf", str(bad))
    line = _one_line_error(status, err)
    assert "nolimit.urdf" in line and joint.group(1) in line and "limits" in line


def test_a_camera_folder_not_in_the_calibration_is_ignored_with_a_warning(take):
    from tracker.camera.rig import Rig
    from tracker.io.frames import TakeFrames

    shutil.copytree(take / "images" / "cam3", take / "images" / "spare")
    rig = Rig.load(take / "calibration.toml")
    with pytest.warns(UserWarning, match=r"spare have frames but are not in the calibration"):
        frames = TakeFrames(take, {c.name: c.size for c in rig.cameras})
    assert frames.cameras == rig.names
    frames.close()


def test_track_resume_on_the_command_line_continues_to_the_same_result(take, capsys, tmp_path):
    from tracker.io.results import read_results

    whole, part = tmp_path / "whole", tmp_path / "part"
    common = ["--quiet", "--workers", "1", "--init", str(take / "truth.trc")]
    assert main(["track", str(take), "--out", str(whole), *common]) == 0
    assert main(["track", str(take), "--out", str(part), "--frames", "2", *common]) == 0
    assert len(read_results(part).frames) == 2
    assert main(["track", str(take), "--out", str(part), "--resume", "--quiet", "--workers", "1"]) == 0
    capsys.readouterr()
    a, b = read_results(whole), read_results(part)
    assert len(b.frames) == 3 and b.summary["resumed_from"] == 2
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-9)
