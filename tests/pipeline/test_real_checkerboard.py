"""``tracker cameras intrinsics`` on real images: Pose2Sim's demo checkerboard of camera 02, at
half resolution (tests/data/pose2sim_checkerboard/README.md), against Pose2Sim's own result from
the same images (its Calib_scene.toml, scaled to half resolution)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tracker.camera.camera import Camera
from tracker.camera.rig import Rig
from tracker.cli.main import main

DATA = Path(__file__).resolve().parents[1] / "data" / "pose2sim_checkerboard"
#: Pose2Sim 0.10.30's Calib_scene.toml, camera int_cam02_img (1088 x 1920): the reference
POSE2SIM_K = np.array([[1675.7080607483433, 0.0, 555.7798754387691], [0.0, 1675.4079150009259, 937.7259328417255], [0.0, 0.0, 1.0]])  # fmt: skip
POSE2SIM_DIST = [-0.05205993968544501, 0.14917865330192143, 1.6726989091268645e-05, -0.0006545682909903758]


def test_real_checkerboard_images_give_pose2sims_intrinsics(tmp_path, capsys):
    out = tmp_path / "intrinsics.toml"
    argv = [
        "cameras",
        "intrinsics",
        str(DATA),
        "--checkerboard",
        "4x7",
        "--square",
        "0.06",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    # one of the seven has the board cut by the image border: OpenCV finds whole boards only
    assert "cam02: board in 6 of 7 frames (rejected: 1 no board)" in capsys.readouterr().out
    (got,) = Rig.load(out)
    ref = Camera("ref", POSE2SIM_K, POSE2SIM_DIST, np.eye(3), np.zeros(3), (1088, 1920)).scaled(0.5)
    assert got.size == (544, 960)
    # the targets at full resolution: focal within 0.5 %, principal point within 5 px
    # (2.5 px here); at full resolution the two agree to 0.001 % and 0.03 px (docs/results.md),
    # the halving and the JPEG cost 0.1 % and 1.6 px
    assert got.K[0, 0] == pytest.approx(ref.K[0, 0], rel=0.005)
    assert got.K[1, 1] == pytest.approx(ref.K[1, 1], rel=0.005)
    assert np.abs(got.K[:2, 2] - ref.K[:2, 2]).max() < 2.5
    report = json.loads((tmp_path / "intrinsics_report.json").read_text())["cameras"]["cam02"]
    assert report["rms_px"] <= 1.0  # the target; 0.09 px here
    assert report["frames_used"] == [f"cam02_0{i}_int.jpg" for i in (1, 2, 3, 4, 5, 7)]
