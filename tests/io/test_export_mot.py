""".mot export (OpenSim's header, degrees, metres) and export_result on a result folder."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tracker.body import Body
from tracker.errors import FormatError
from tracker.io.axes import LINK_TO_OSIM_BODY, ZUP_TO_YUP, to_y_up
from tracker.io.export import export_result
from tracker.io.mot import ROOT_MOT_NAMES, read_mot, write_mot
from tracker.io.qcsv import q_names
from tracker.io.results import ResultWriter


@pytest.fixture(scope="module")
def body() -> Body:
    return Body.from_urdf(None)


@pytest.fixture(scope="module")
def motion(body) -> np.ndarray:
    rng = np.random.default_rng(11)
    return np.stack([body.random_configuration(rng, spread=0.6) for _ in range(6)])


def write_result(folder, body: Body, qs: np.ndarray, rate: float = 30.0, first_frame: int = 0):
    """A result folder as track_take writes it (q.csv, keypoints.trc, frames.csv, body.urdf)."""
    with ResultWriter(folder, body.joint_names, body.keypoint_names, rate) as w:
        for i, q in enumerate(qs):
            diag = dict(
                iterations=5 + i % 3, rms_px=1.0 + 0.1 * i, n_points=900, fit_ms=20.0, failed=False, flags=""
            )
            w.write(first_frame + i, q, body.keypoints(q), diag)
        w.write_summary({"frames": len(qs)})
    (folder / "body.urdf").write_text(body.description.xml)
    return folder


def test_mot_has_opensims_header_and_degrees(tmp_path, body, motion):
    names = q_names(body.joint_names)
    write_mot(tmp_path / "m.mot", names, motion, rate=50.0, name="walk")
    lines = (tmp_path / "m.mot").read_text().splitlines()
    end = lines.index("endheader")
    assert lines[0] == "walk"
    header = lines[1:end]
    for line in (
        "version=1",
        f"nRows={len(motion)}",
        f"nColumns={1 + 6 + len(body.joint_names)}",
        "inDegrees=yes",
    ):
        assert line in header
    columns = lines[end + 1].split("\t")
    assert columns[0] == "time"
    assert tuple(columns[1:7]) == ROOT_MOT_NAMES
    assert columns[7:] == list(body.joint_names)
    mot = read_mot(tmp_path / "m.mot")
    assert mot.in_degrees and mot.values.shape == (len(motion), 6 + len(body.joint_names))
    np.testing.assert_allclose(mot.times, np.arange(len(motion)) / 50.0, atol=1e-6)
    # pelvis_tx, ty, tz: metres in the Y-up ground, (y, z, x) of our world
    np.testing.assert_allclose(mot.values[:, 3:6], to_y_up(motion[:, :3]), atol=1e-8)
    np.testing.assert_allclose(mot.values[:, 6:], np.degrees(motion[:, 7:]), atol=1e-6)  # degrees
    # tilt, list, rotation turn the OpenSim pelvis axes about Z, X, Y into the ground's
    R = Rotation.from_euler("ZXY", mot.values[:, :3], degrees=True).as_matrix()
    R_true = ZUP_TO_YUP @ Rotation.from_quat(motion[:, 3:7]).as_matrix() @ LINK_TO_OSIM_BODY.T
    np.testing.assert_allclose(R, R_true, atol=1e-7)


def test_mot_of_joint_angles_only_has_no_root_columns(tmp_path, body, motion):
    write_mot(tmp_path / "a.mot", body.joint_names, motion[:, 7:], rate=30.0)
    mot = read_mot(tmp_path / "a.mot")
    assert mot.columns == tuple(body.joint_names)
    np.testing.assert_allclose(mot.values, np.degrees(motion[:, 7:]), atol=1e-6)


def test_read_mot_names_the_file_without_endheader(tmp_path):
    bad = tmp_path / "bad.mot"
    bad.write_text("name\nversion=1\ntime\tx\n0\t1\n")
    with pytest.raises(FormatError, match="bad.mot.*endheader"):
        read_mot(bad)


def test_export_result_writes_both_formats_with_the_runs_times(tmp_path, body, motion):
    result = write_result(tmp_path / "result", body, motion, rate=25.0, first_frame=3)
    mot_path = export_result(result, "mot", tmp_path / "out.mot")
    mot = read_mot(mot_path)
    np.testing.assert_allclose(mot.times, (3 + np.arange(len(motion))) / 25.0, atol=1e-6)
    bvh_path = export_result(result, "bvh")
    assert bvh_path == result / "motion.bvh"
    text = bvh_path.read_text()
    assert text.startswith("HIERARCHY\nROOT pelvis\n")
    assert f"Frames: {len(motion)}\nFrame Time: 0.04000000\n" in text


def test_export_result_rejects_unknown_format_and_missing_body(tmp_path, body, motion):
    result = write_result(tmp_path / "result", body, motion[:2])
    with pytest.raises(FormatError, match="unknown format 'fbx'"):
        export_result(result, "fbx", tmp_path / "x.fbx")
    (result / "body.urdf").unlink()
    with pytest.raises(FormatError, match="body.urdf"):
        export_result(result, "bvh", tmp_path / "x.bvh")
