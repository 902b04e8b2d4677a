"""Marker export for Pose2Sim: ``tracker export --format trc`` (Y-up, Pose2Sim's Head)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from test_export_mot import write_result

from tracker.body import Body
from tracker.io import bvh_skeleton
from tracker.io.axes import ZUP_TO_YUP, from_y_up, to_y_up
from tracker.io.export import export_result
from tracker.io.markers import top_of_head
from tracker.io.trc import read_trc


@pytest.fixture(scope="module")
def body() -> Body:
    return Body.from_urdf(None)


@pytest.fixture(scope="module")
def result(tmp_path_factory, body):
    rng = np.random.default_rng(5)
    qs = np.stack([body.random_configuration(rng, spread=0.6) for _ in range(5)])
    return write_result(tmp_path_factory.mktemp("trc") / "result", body, qs, rate=60.0, first_frame=2)


def test_one_y_up_convention_is_pose2sims_zup2yup():
    p = np.array([[1.0, 2.0, 3.0]])
    # Pose2Sim's zup2yup: (X, Y, Z) = (y, z, x)
    np.testing.assert_array_equal(to_y_up(p), [[2.0, 3.0, 1.0]])
    np.testing.assert_array_equal(from_y_up(to_y_up(p)), p)
    assert np.linalg.det(ZUP_TO_YUP) == pytest.approx(1.0)  # a rotation, no mirror
    np.testing.assert_array_equal(bvh_skeleton.AXES["y"], ZUP_TO_YUP)


def test_trc_export_is_y_up_keypoints_with_the_top_of_the_head(result, body):
    path = export_result(result, "trc")
    assert path == result / "markers.trc"
    ours = read_trc(result / "keypoints.trc")
    raw = read_trc(path)  # as it is in the file
    back = read_trc(path, up="y")
    assert raw.names == ours.names and raw.rate == 60.0
    np.testing.assert_array_equal(raw.frame_numbers, ours.frame_numbers)
    np.testing.assert_allclose(raw.points, to_y_up(back.points), atol=1e-12)
    # the file's Y is our z: the head is above the ankles
    head = ours.names.index("Head")
    others = [i for i, n in enumerate(ours.names) if n != "Head"]
    np.testing.assert_allclose(back.points[:, others], ours.points[:, others], atol=1e-9)
    from tracker.io.qcsv import read_q_csv

    _, qs, _ = read_q_csv(result / "q.csv")
    top = top_of_head(body, qs)
    np.testing.assert_allclose(back.points[:, head], top, atol=1e-9)
    neck = ours.names.index("Neck")
    # Pose2Sim's Head is the top of the head: farther from Neck than our head centre
    assert np.all(
        np.linalg.norm(top - ours.points[:, neck], axis=1)
        > np.linalg.norm(ours.points[:, head] - ours.points[:, neck], axis=1) + 0.05
    )


def test_trc_export_keeps_z_up_when_asked(result):
    path = export_result(result, "trc", result / "z.trc", up="z")
    ours = read_trc(result / "keypoints.trc")
    np.testing.assert_allclose(read_trc(path).points[:, 0], ours.points[:, 0], atol=1e-9)  # Hip


def _pose2sim_available() -> bool:
    return all(importlib.util.find_spec(m) is not None for m in ("opensim", "Pose2Sim"))


@pytest.mark.skipif(not _pose2sim_available(), reason="needs opensim and Pose2Sim (pip install pose2sim)")
def test_pose2sim_ik_on_our_y_up_trc_gives_our_pelvis(tmp_path):
    # Pose2Sim's own scaling + IK (Halpe26) on our exported TRC: the hip joint centres within
    # 5 cm of our root, the pelvis tilt within 10 degrees of ours (the targets; measured
    # 2.2 cm and 1.6 degrees on the walk clip, bench/pose2sim_ik.py)
    # a fresh interpreter: OpenSim's own casadi clashes with the tracker's once that is loaded
    import json
    import subprocess
    import sys

    bench = Path(__file__).resolve().parents[2] / "bench" / "pose2sim_ik.py"
    code = (
        "import importlib.util, json, sys; from pathlib import Path\n"
        f"spec = importlib.util.spec_from_file_location('b', {str(bench)!r})\n"
        "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m)\n"
        f"print(json.dumps(m.run(20, Path({str(tmp_path)!r}))))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    assert figures["hip_centres_vs_root_m_max"] < 0.05
    assert figures["tilt_diff_deg_max_abs"] < 10.0
    assert 0.7 < figures["pelvis_height_m"] < 1.2


def test_c3d_export_reads_back_as_the_trc_markers_in_millimetres(result):
    ezc3d = pytest.importorskip("ezc3d", reason="C3D export needs ezc3d")
    path = export_result(result, "c3d")
    assert path == result / "markers.c3d"
    c3d = ezc3d.c3d(str(path))
    point = c3d["parameters"]["POINT"]
    assert point["UNITS"]["value"] == ["mm"] and point["RATE"]["value"][0] == 60.0
    assert c3d["header"]["points"]["first_frame"] == 3  # the run's first frame (2), 1-based
    trc = read_trc(export_result(result, "trc", result / "z.trc", up="z"))
    assert tuple(point["LABELS"]["value"]) == trc.names
    mm = np.transpose(c3d["data"]["points"][:3], (2, 1, 0))
    # float32 in the file: 1e-4 mm at a few metres
    np.testing.assert_allclose(mm / 1000.0, trc.points, atol=1e-6)
    from tracker.io.c3d import read_c3d

    np.testing.assert_allclose(read_c3d(path).points, trc.points, atol=1e-6)


def test_c3d_writes_a_missing_marker_as_invalid_and_y_up_on_request(tmp_path):
    pytest.importorskip("ezc3d", reason="C3D export needs ezc3d")
    from tracker.io.c3d import read_c3d, write_c3d

    rng = np.random.default_rng(2)
    P = rng.normal(size=(4, 3, 3))
    P[1, 2] = np.nan
    write_c3d(tmp_path / "y.c3d", ["a", "b", "c"], P, 50.0, up="y")
    back = read_c3d(tmp_path / "y.c3d", up="y")
    assert np.isnan(back.points[1, 2]).all() and np.isnan(back.points).sum() == 3
    np.testing.assert_allclose(back.points[~np.isnan(P)], P[~np.isnan(P)], atol=1e-6)
    raw = read_c3d(tmp_path / "y.c3d")
    np.testing.assert_allclose(raw.points[0], to_y_up(P[0]), atol=1e-6)
