"""Qualisys .qca.txt calibrations (the Pose2Sim demos' format) against TOML written from the same numbers."""

from pathlib import Path

import numpy as np
import pytest

from tracker.camera.rig import Rig
from tracker.errors import CalibrationError

DATA = Path(__file__).resolve().parents[1] / "data"


def _toml_from_numbers(path: Path) -> None:
    """The two cameras of two_cameras.qca.txt, converted by hand (docs/formats.md's rules)."""
    F = np.diag([1.0, -1.0, -1.0])
    rows = []
    cams = {
        "cam01": dict(
            fu=107599.671875, fv=107588.828125, cu=34110.316406, cv=60680.792969,
            d=(-0.046183, 0.139983, 0.000608, 0.00069),
            R=((0.5536380477336265, 0.8046719867383512, 0.2144479094331626),
               (-0.4345300743838753, 0.05946489349975602, 0.8986921279821063),
               (0.7104002579937896, -0.5907342212870501, 0.3825762057979294)),
            C=(1460.2323709212087, -1909.1590482454608, 1896.5058524092062),
        ),
        "cam02": dict(
            fu=107118.695313, fv=107123.023438, cu=34207.652344, cv=61646.457031,
            d=(-0.047847, 0.136786, 0.000972, 0.000291),
            R=((-0.1966832217091926, 0.979523227309506, -0.043011131806342306),
               (-0.31478107085300017, -0.02153908797812718, 0.9489198834051846),
               (0.9285626460991909, 0.20017570994064315, 0.3125717476340885)),
            C=(2582.0136248568124, 706.5662881637625, 1690.9818366061595),
        ),
    }  # fmt: skip
    import cv2

    for name, c in cams.items():
        Rq = np.array(c["R"])
        R = F @ Rq
        t = F @ (-Rq @ (np.array(c["C"]) / 1000))
        K = [[c["fu"] / 64, 0, c["cu"] / 64], [0, c["fv"] / 64, c["cv"] / 64], [0, 0, 1]]
        rvec = cv2.Rodrigues(R)[0].ravel()
        rows.append(
            f'[{name}]\nname = "{name}"\nsize = [1088, 1920]\nmatrix = {K}\n'
            f"distortions = {list(c['d'])}\nrotation = {rvec.tolist()}\n"
            f"translation = {t.tolist()}\nfisheye = false\n"
        )
    path.write_text("\n".join(rows))


def test_qca_matches_a_toml_written_from_the_same_numbers(tmp_path):
    qca = Rig.load(DATA / "two_cameras.qca.txt")
    _toml_from_numbers(tmp_path / "calib.toml")
    toml = Rig.load(tmp_path / "calib.toml")
    assert qca.names == toml.names == ("cam01", "cam02")
    X = np.array([[0.0, 0.0, 1.0], [-1.0, 0.2, 0.5], [0.3, -0.4, 1.6]])
    for a, b in zip(qca.cameras, toml.cameras, strict=True):
        assert a.size == b.size == (1088, 1920)
        np.testing.assert_allclose(a.K, b.K, rtol=1e-12)
        np.testing.assert_allclose(a.dist, b.dist, rtol=1e-12)
        # the reader snaps Rq to the nearest rotation (it is orthonormal to ~1e-9 as written)
        np.testing.assert_allclose(a.R, b.R, atol=1e-8)
        np.testing.assert_allclose(a.project(X), b.project(X), atol=1e-4)  # px


def test_qca_camera_centre_is_the_written_position():
    rig = Rig.load(DATA / "two_cameras.qca.txt")
    np.testing.assert_allclose(
        rig["cam01"].center, [1.4602323709212087, -1.9091590482454608, 1.8965058524092062], atol=1e-9
    )


def test_qca_missing_field_names_file_camera_and_attribute(tmp_path):
    text = (DATA / "two_cameras.qca.txt").read_text().replace('focalLengthU="107118.695313" ', "", 1)
    bad = tmp_path / "bad.qca.txt"
    bad.write_text(text)
    with pytest.raises(
        CalibrationError, match=r"bad\.qca\.txt: camera 'cam02': <intrinsic> has no attribute 'focalLengthU'"
    ):
        Rig.load(bad)


def test_qca_that_is_not_xml_is_a_calibration_error(tmp_path):
    bad = tmp_path / "x.qca.txt"
    bad.write_text("not xml at all")
    with pytest.raises(CalibrationError, match="not a Qualisys calibration"):
        Rig.load(bad)


def test_qca_distortion_is_that_of_a_checkerboard_calibration_of_the_same_camera(tmp_path):
    """An independent check of the distortion's units: camera 02 of the Pose2Sim demo,
    calibrated from its real checkerboard images (``tracker cameras intrinsics``, the
    half-resolution sample in tests/data; distortion coefficients do not depend on the image
    scale), against the Qualisys calibration of the same camera. Read as written, k1 and k2 are
    0.0055 and 0.020 from the checkerboard's (-0.053, 0.157; two calibrations, 7 boards against
    a Qualisys wand); divided by 64 (Pose2Sim's reading) they would be 0.053 and 0.155 off. The
    bounds, 0.01 and 0.03, sit between."""
    from tracker.cli.main import main

    out = tmp_path / "intrinsics.toml"
    board = DATA / "pose2sim_checkerboard"
    assert main(["cameras", "intrinsics", str(board), "--checkerboard", "4x7", "--square", "0.06",
                 "--out", str(out)]) == 0  # fmt: skip
    (fitted,) = Rig.load(out)
    qca = Rig.load(DATA / "two_cameras.qca.txt")["cam02"]
    assert abs(qca.dist[0] - fitted.dist[0]) < 0.01
    assert abs(qca.dist[1] - fitted.dist[1]) < 0.03
