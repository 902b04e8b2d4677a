"""``tracker cameras intrinsics`` and ``tracker cameras extrinsics`` on folders of board images
rendered through three known cameras (640 x 480, with distortion): the files they write, read
back by the tracker's reader, and the one-line errors on bad input."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from tracker.camera.boards import Checkerboard
from tracker.camera.calibration_files import load_cameras
from tracker.camera.camera import Camera
from tracker.camera.rig import Rig
from tracker.cli.main import main
from tracker.synth.board_images import board_facing, board_on_floor, render_board

BOARD = Checkerboard(9, 6, 0.12)
ARGS = ["--checkerboard", "9x6", "--square", "0.12"]
DIST = (-0.1, 0.04, 0.001, -0.001, 0.0)
RIG = Rig(tuple(Camera.look_at(f"cam{i}", (3.0 * np.cos(a), 3.0 * np.sin(a), h), (0.4, 0.3, 0.3), (640, 480), 60, dist=DIST)
                for i, (a, h) in enumerate([(-0.6, 2.0), (0.3, 2.6), (1.2, 2.2)])))  # fmt: skip
BEHIND = board_on_floor((0.0, 0.0, 50.0))  # above every camera, facing up: nobody sees it


def write(folder, name: str, images) -> None:
    (folder / name).mkdir(parents=True, exist_ok=True)
    for i, img in enumerate(images):
        cv2.imwrite(str(folder / name / f"{name}_{i:02d}.png"), img)


def close_views(cam: Camera, rng, n: int):
    """``n`` boards 1.6-2.2 m in front of ``cam``, across the image, tilted up to 35 degrees."""
    out = []
    for u, v in rng.uniform(0.35, 0.65, (n, 2)):
        ray = cam.unproject(np.array([u * cam.width, v * cam.height]))
        T = board_facing(
            BOARD,
            cam.center + rng.uniform(1.6, 2.2) * ray,
            -cam.R[2],
            rng.uniform(-0.6, 0.6, 3) * [1, 1, 0.2],
        )
        out.append(render_board(cam, BOARD, T, supersample=2, rng=rng))
    return out


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """intrinsics/: per camera 10 close boards, one frame without a board and one blurred;
    extrinsics/: the floor board (frame 0) and 8 boards waved in the middle, all three cameras."""
    root = tmp_path_factory.mktemp("calib")
    rng = np.random.default_rng(0)
    for cam in RIG:
        boards = close_views(cam, rng, 11)
        blank = render_board(cam, BOARD, BEHIND, rng=rng)
        write(
            root / "intrinsics",
            f"int_{cam.name}_img",
            [*boards[:10], blank, cv2.GaussianBlur(boards[10], (0, 0), 2.5)],
        )
    placements = [board_on_floor()] + [
        board_facing(BOARD, np.array([0.4, 0.3, 1.0]) + rng.uniform(-0.3, 0.3, 3), [np.cos(a), np.sin(a)], rng.uniform(-0.3, 0.3, 3))
        for a in rng.uniform(-0.6, 1.2, 8)
    ]  # fmt: skip
    for cam in RIG:
        write(
            root / "extrinsics",
            cam.name,
            [render_board(cam, BOARD, T, supersample=2, rng=rng) for T in placements],
        )
    return root


def test_intrinsics_then_extrinsics_write_what_the_tracker_reads(folders, tmp_path, capsys):
    intr = tmp_path / "intrinsics.toml"
    # --max-blur 4: the sharp renders' edges rise over ~1.5 px, the blurred one's (sigma 2.5) over ~6.5
    assert (
        main(
            [
                "cameras",
                "intrinsics",
                str(folders / "intrinsics"),
                *ARGS,
                "--max-blur",
                "4",
                "--out",
                str(intr),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "cam0: board in 10 of 12 frames (rejected: 1 blurred, 1 no board)" in out
    cams = {c.name: c for c in Rig.load(intr)}  # Pose2Sim's int_cam0_img -> cam0
    assert sorted(cams) == ["cam0", "cam1", "cam2"]
    for true in RIG:
        got = cams[true.name]
        # ten views of a board filling a third of the image: focal within 1 %, centre within 5 px
        assert got.K[0, 0] == pytest.approx(true.K[0, 0], rel=0.01)
        assert np.abs(got.K[:2, 2] - true.K[:2, 2]).max() < 5.0
        assert got.R == pytest.approx(np.eye(3)) and got.t == pytest.approx(np.zeros(3))
    report = json.loads((tmp_path / "intrinsics_report.json").read_text())
    cam0 = report["cameras"]["cam0"]
    assert cam0["rejected"] == {"no board": 1, "blurred": 1}
    assert len(cam0["frames_used"]) == 10 and cam0["frames_used"][0].startswith("int_cam0_img_")
    assert cam0["rms_px"] < 0.3  # no noise added here: the renderer's and detector's own

    calib = tmp_path / "calibration.toml"
    argv = [
        "cameras",
        "extrinsics",
        str(folders / "extrinsics"),
        *ARGS,
        "--intrinsics",
        str(intr),
        "--out",
        str(calib),
    ]
    assert main(argv) == 0
    rig = Rig.load(calib)
    for got, true in zip(rig, RIG, strict=True):
        # the world is the floor board of frame 0 (the true world); with intrinsics fitted from
        # ten views, a centimetre
        assert np.linalg.norm(got.center - true.center) < 0.01, (got.name, got.center, true.center)
    report = json.loads((tmp_path / "calibration_report.json").read_text())
    shared = report["board_views_shared"]
    assert sorted(shared) == ["cam0-cam1", "cam0-cam2", "cam1-cam2"]
    # every pair sees the floor board; the waved ones face some cameras only (9 frames in all)
    assert all(1 <= n <= 9 for n in shared.values()) and sum(shared.values()) > 3
    assert all(
        report["board_views"][f"cam{c}"] >= max(shared[k] for k in shared if str(c) in k) for c in range(3)
    )
    assert report["world"] == "floor board" and report["floor_frame"] == "cam0_00.png"
    assert max(report["rms_px"].values()) < 0.5
    picture = cv2.imread(str(tmp_path / "calibration_rig.png"))
    assert picture is not None and picture.shape == (600, 1600, 3) and picture.std() > 5
    # the file round-trips through the tracker's reader exactly
    again = tmp_path / "again.toml"
    from tracker.camera.calibration_files import save_toml

    save_toml(load_cameras(calib), again)
    assert again.read_text() == calib.read_text()


def test_the_calibration_reads_in_pose2sim_if_installed(folders, tmp_path):
    common = pytest.importorskip("Pose2Sim.common")
    calib = tmp_path / "calibration.toml"
    assert main(["cameras", "extrinsics", str(folders / "extrinsics"), *ARGS, "--out", str(calib)]) == 0
    params = common.retrieve_calib_params(str(calib))  # Pose2Sim 0.10: a dict of lists, file order
    for k, cam in enumerate(Rig.load(calib)):
        assert np.allclose(params["K"][k], cam.K) and np.allclose(params["R_mat"][k], cam.R)
        assert np.allclose(params["T"][k], cam.t) and list(params["S"][k]) == list(cam.size)


def _run(argv, capsys) -> tuple[int, str]:
    status = main(argv)
    return status, capsys.readouterr().err


def test_a_folder_without_a_board_names_the_camera_and_folder(folders, tmp_path, capsys):
    src = folders / "intrinsics" / "int_cam0_img"
    write(tmp_path / "d", "cam0", [cv2.imread(str(p)) for p in sorted(src.iterdir())])
    write(tmp_path / "d", "cam1", [render_board(RIG[1], BOARD, BEHIND)] * 3)
    status, err = _run(
        ["cameras", "intrinsics", str(tmp_path / "d"), *ARGS, "--out", str(tmp_path / "i.toml")], capsys
    )
    assert status == 2
    assert (
        f"tracker cameras: error: camera 'cam1': no usable board in any of the 3 frames of {tmp_path / 'd' / 'cam1'} (3 no board)"
        in err
    )
    assert "Traceback" not in err and not (tmp_path / "i.toml").exists()


def test_images_of_two_sizes_in_one_camera_name_both_files(tmp_path, capsys):
    write(tmp_path / "d", "cam0", [np.zeros((480, 640), np.uint8), np.zeros((240, 320), np.uint8)])
    status, err = _run(
        ["cameras", "intrinsics", str(tmp_path / "d"), *ARGS, "--out", str(tmp_path / "i.toml")], capsys
    )
    assert status == 2
    assert "camera 'cam0': images of different sizes in" in err
    assert "cam0_00.png is 640x480, cam0_01.png is 320x240" in err


def _frames(folders, camera: int, keep: set[int]):
    """Camera ``camera``'s extrinsics frames, blank except those in ``keep``."""
    files = sorted((folders / "extrinsics" / f"cam{camera}").iterdir())
    blank = render_board(RIG[camera], BOARD, BEHIND)
    return [cv2.imread(str(f)) if i in keep else blank for i, f in enumerate(files)]


def _true_intrinsics(tmp_path) -> str:
    from tracker.camera.calibration_files import save_toml

    save_toml(RIG, tmp_path / "true.toml")
    return str(tmp_path / "true.toml")


def test_a_board_never_seen_by_two_cameras_at_once_is_an_error(folders, tmp_path, capsys):
    for c in range(3):
        write(tmp_path / "d", f"cam{c}", _frames(folders, c, {1 + c, 4 + c}))
    argv = ["cameras", "extrinsics", str(tmp_path / "d"), *ARGS, "--intrinsics", _true_intrinsics(tmp_path)]
    status, err = _run([*argv, "--out", str(tmp_path / "c.toml")], capsys)
    assert status == 2 and "the board is never seen by two cameras at once" in err


def test_a_camera_sharing_no_view_is_named_and_left_out_with_partial(folders, tmp_path, capsys):
    keep = [{0, 1, 2, 3, 4}, {0, 1, 2, 3, 4}, {6, 7, 8}]  # cam2 sees the board only when nobody else does
    for c in range(3):
        write(tmp_path / "d", f"cam{c}", _frames(folders, c, keep[c]))
    argv = ["cameras", "extrinsics", str(tmp_path / "d"), *ARGS, "--intrinsics", _true_intrinsics(tmp_path),
            "--out", str(tmp_path / "c.toml")]  # fmt: skip
    status, err = _run(argv, capsys)
    assert status == 2
    assert "camera(s) cam2 share no board view with cam0, cam1" in err and "--partial" in err
    assert not (tmp_path / "c.toml").exists()
    assert main([*argv, "--partial"]) == 0
    assert "warning: cam2 left out (--partial)" in capsys.readouterr().out
    assert Rig.load(tmp_path / "c.toml").names == ("cam0", "cam1")


@pytest.mark.parametrize(
    ("extra", "message"),
    [(["--charuco", "5x7", "--square", "0.04"], "--marker must be given with --charuco"),
     (["--checkerboard", "4x4", "--square", "0.04"], "--checkerboard must be a board with different COLS and ROWS"),
     (["--checkerboard", "4x7", "--square", "0"], "--square must be a length in metres > 0")],
)  # fmt: skip
def test_a_bad_board_option_is_one_line_naming_the_flag(tmp_path, capsys, extra, message):
    (tmp_path / "cam0").mkdir()
    status, err = _run(
        ["cameras", "intrinsics", str(tmp_path), *extra, "--out", str(tmp_path / "i.toml")], capsys
    )
    assert status == 2 and message in err and err.count("\n") == 1


def test_an_out_in_a_missing_folder_is_refused_before_the_work(tmp_path, capsys):
    out = tmp_path / "nowhere" / "i.toml"
    status, err = _run(["cameras", "intrinsics", str(tmp_path), *ARGS, "--out", str(out)], capsys)
    assert status == 2 and f"its folder {out.parent} does not exist" in err


def test_a_folder_without_cameras_says_what_it_expects(tmp_path, capsys):
    status, err = _run(
        ["cameras", "intrinsics", str(tmp_path), *ARGS, "--out", str(tmp_path / "i.toml")], capsys
    )
    assert status == 2 and "no camera found: expected one folder of images" in err


def test_the_parent_of_the_camera_folders_gets_a_hint(folders, capsys):
    status, err = _run(
        ["cameras", "intrinsics", str(folders), *ARGS, "--out", str(folders / "i.toml")], capsys
    )
    assert (
        status == 2
        and f"extrinsics/, intrinsics/ hold folders: pass one of them, e.g. {folders / 'extrinsics'}" in err
    )


def test_a_camera_given_as_a_video_is_read_frame_by_frame(folders, tmp_path, capsys):
    files = sorted((folders / "intrinsics" / "int_cam0_img").iterdir())[:10]
    (tmp_path / "d").mkdir()
    writer = cv2.VideoWriter(
        str(tmp_path / "d" / "cam0.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 480)
    )
    for f in files:
        writer.write(cv2.imread(str(f)))
    writer.release()
    assert main(["cameras", "intrinsics", str(tmp_path / "d"), *ARGS, "--out", str(tmp_path / "i.toml")]) == 0
    assert "cam0: board in 10 of 10 frames" in capsys.readouterr().out
    report = json.loads((tmp_path / "i_report.json").read_text())
    assert report["cameras"]["cam0"]["frames_used"][0] == "cam0.avi frame 0"


def test_a_charuco_board_calibrates_through_the_command_line(tmp_path, capsys):
    from tracker.camera.boards import CharucoBoard

    charuco = CharucoBoard.from_text("7x5", 0.1, 0.075, "DICT_4X4_50")
    cam, rng = RIG[0], np.random.default_rng(7)
    images = []
    for u, v in rng.uniform(0.4, 0.6, (8, 2)):
        ray = cam.unproject(np.array([u * cam.width, v * cam.height]))
        T = board_facing(
            charuco,
            cam.center + rng.uniform(1.2, 1.5) * ray,
            -cam.R[2],
            rng.uniform(-0.6, 0.6, 3) * [1, 1, 0.2],
        )
        images.append(render_board(cam, charuco, T, supersample=2, rng=rng))
    write(tmp_path / "d", "cam0", images)
    argv = ["cameras", "intrinsics", str(tmp_path / "d"), "--charuco", "7x5", "--square", "0.1", "--marker", "0.075",
            "--out", str(tmp_path / "i.toml")]  # fmt: skip
    assert main(argv) == 0
    assert "cam0: board in 8 of 8 frames" in capsys.readouterr().out
    (got,) = Rig.load(tmp_path / "i.toml")
    assert got.K[0, 0] == pytest.approx(cam.K[0, 0], rel=0.01)  # 8 views, no noise added: 1 %


def test_a_deleted_image_in_a_numbered_folder_is_a_missing_frame_not_an_error(folders, tmp_path, capsys):
    files = sorted((folders / "intrinsics" / "int_cam0_img").iterdir())[:6]
    (tmp_path / "d" / "cam0").mkdir(parents=True)
    for k, f in enumerate(files):
        if k != 2:  # the user deleted 000002.png
            (tmp_path / "d" / "cam0" / f"{k:06d}.png").write_bytes(f.read_bytes())
    assert main(["cameras", "intrinsics", str(tmp_path / "d"), *ARGS, "--out", str(tmp_path / "i.toml")]) == 0
    assert "cam0: board in 5 of 6 frames (rejected: 1 missing)" in capsys.readouterr().out
