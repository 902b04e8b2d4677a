"""Understandable output (issue 27, section 3): Pose2Sim camera names matched by number,
native-library lines kept off the terminal and empty or broken videos named with what to do,
every frame flag explained, overlays with a legend, lines that survive scaling and a sheet cut
around the body, and one OpenCV however pip ordered its two wheels.

Takes are tiny (3 cameras, 160x120, 3 frames); the HD take is that one upscaled (no rendering).
"""

from __future__ import annotations

import ast
import base64
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import cv2
import numpy as np
import pytest

from tracker.camera.rig import Rig
from tracker.cli import main
from tracker.errors import OptionError
from tracker.io.camera_match import CameraMatchError, camera_number, match_camera_folders, parse_camera_map
from tracker.synth.clip import shipped_clip, synthesise_take

REPO = Path(__file__).resolve().parents[2]
SIZE = (160, 120)
CAMERAS = ("cam0", "cam1", "cam2")
POSE2SIM = ("int_cam01_img", "int_cam02_img", "int_cam03_img")


@pytest.fixture(scope="module")
def clean_take(tmp_path_factory):
    out = tmp_path_factory.mktemp("take") / "take"
    synthesise_take(shipped_clip("walk"), out, cameras=3, size=SIZE, frames=3, seed=2)
    return out


def _cli(*args) -> subprocess.CompletedProcess:
    """``tracker ARGS`` in a fresh process: what reaches the terminal, native lines included."""
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    env.pop("OPENCV_FFMPEG_LOGLEVEL", None)  # the user's setting would win over the tracker's
    return subprocess.run([sys.executable, "-m", "tracker.cli", *map(str, args)], capture_output=True,
                          text=True, env=env, timeout=300)  # fmt: skip


def _renamed(take: Path, out: Path, calibration: dict[str, str], folders: dict[str, str]) -> Path:
    """A copy of ``take`` whose calibration names and frame folders (images, masks, background)
    are renamed: ``calibration`` / ``folders`` map the synthetic names to the new ones."""
    shutil.copytree(take, out)
    for old, new in folders.items():
        for kind in ("images", "masks", "background"):
            (out / kind / old).rename(out / kind / new)
    calib = out / "calibration.toml"
    text = calib.read_text()
    for old, new in calibration.items():
        text = text.replace(f'name = "{old}"', f'name = "{new}"')
    calib.write_text(text)
    meta = json.loads((out / "take.json").read_text())
    meta["cameras"] = [calibration.get(c, c) for c in meta["cameras"]]
    (out / "take.json").write_text(json.dumps(meta))
    return out


def _pose2sim(take: Path, out: Path) -> Path:
    """Pose2Sim's naming: ``int_cam01_img`` in the calibration, ``cam01`` folders."""
    folders = {c: f"cam{i + 1:02d}" for i, c in enumerate(CAMERAS)}
    return _renamed(take, out, dict(zip(CAMERAS, POSE2SIM, strict=True)), folders)


def _track(take: Path, out: Path, *extra) -> int:
    return main(["track", str(take), "--init", str(take / "truth.trc"), "--out", str(out), "--quiet",
                 "--workers", "1", "--frames", "2", *map(str, extra)])  # fmt: skip


def _one_error_line(err: str, command: str = "track") -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err  # one line: no traceback, no native library's line
    assert lines[0].startswith(f"tracker {command}: error: "), err
    return lines[0]


# --- 1. camera names ----------------------------------------------------------------------------


def test_camera_numbers_are_read_only_from_decorated_names():
    assert [camera_number(n) for n in ("int_cam01_img", "cam01", "cam1", "Camera 3", "ext_cam12_img", "7")] == [
        1, 1, 1, 3, 12, 7,
    ]  # fmt: skip
    assert [camera_number(n) for n in ("gopro1", "cam1_2", "left", "cam1/x")] == [None] * 4


def test_pose2sim_camera_names_track_and_the_mapping_is_printed_in_one_line(clean_take, tmp_path):
    take = _pose2sim(clean_take, tmp_path / "p2s")
    run = _cli("track", take, "--init", take / "truth.trc", "--out", tmp_path / "r", "--quiet",
               "--workers", "1", "--frames", "2")  # fmt: skip
    assert run.returncode == 0, run.stderr
    matched = [ln for ln in run.stderr.splitlines() if "cameras matched by number" in ln]
    assert matched == [
        f"warning: {take}: cameras matched by number: int_cam01_img -> cam01, int_cam02_img -> cam02, "
        "int_cam03_img -> cam03 (--camera-map to say otherwise)"
    ], run.stderr
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["frames"] == 2 and tuple(summary["cameras"]) == POSE2SIM  # the calibration's names


def test_ambiguous_camera_numbers_are_refused_naming_the_cameras(clean_take, tmp_path, capsys):
    take = _pose2sim(clean_take, tmp_path / "p2s")
    shutil.copytree(take / "images" / "cam01", take / "images" / "cam1")  # two folders of camera 1
    assert _track(take, tmp_path / "r") == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "folders cam01 and cam1 both have number 1 (for int_cam01_img)" in line
    assert "--camera-map" in line and str(take) in line
    with pytest.raises(
        CameraMatchError, match="calibration cameras int_cam01_img and cam1_img both have number 1"
    ):
        match_camera_folders(["int_cam01_img", "cam1_img"], ["cam01"])


def test_camera_map_names_folders_that_numbers_cannot_and_the_overlay_follows_it(
    clean_take, tmp_path, capsys
):
    names = {"cam0": "front", "cam1": "left", "cam2": "back"}
    take = _renamed(clean_take, tmp_path / "t", dict(zip(CAMERAS, POSE2SIM, strict=True)), names)
    assert _track(take, tmp_path / "r0") == 2  # nothing to match: the error says how to name them
    line = _one_error_line(capsys.readouterr().err)
    assert (
        "camera 'int_cam01_img'" in line and "front" in line and "--camera-map int_cam01_img=FOLDER" in line
    )
    given = "int_cam01_img=front,int_cam02_img=left,int_cam03_img=back"
    assert _track(take, tmp_path / "r", "--camera-map", given) == 0
    run = json.loads((tmp_path / "r" / "run.json").read_text())
    assert run["options"]["camera_map"] == [list(p) for p in parse_camera_map(given)]
    listing = tmp_path / "cameras.txt"
    listing.write_text(
        "# calibration = folder\nint_cam01_img = front\nint_cam02_img=left, int_cam03_img=back\n"
    )
    assert _track(take, tmp_path / "r2", "--camera-map", listing) == 0
    a, b = ((tmp_path / r / "q.csv").read_text() for r in ("r", "r2"))
    assert a == b
    assert main(["overlay", str(tmp_path / "r"), "--frame", "0", "--sheet", str(tmp_path / "s.png")]) == 0
    capsys.readouterr()
    assert _track(take, tmp_path / "r3", "--camera-map", "int_cam01_img=nowhere") == 2
    assert "--camera-map must be frame folders of" in _one_error_line(capsys.readouterr().err)
    with pytest.raises(OptionError, match="CALIB=FOLDER"):
        parse_camera_map("a=b,c")


def test_calibrate_s_next_line_carries_the_camera_map():
    from tracker.cli.commands import _calibrated_track
    from tracker.cli.parser import build_parser

    args = build_parser().parse_args(
        ["calibrate", "t", "--out", "b.urdf", "--camera-map", "int_cam01_img=front"]
    )
    assert "--camera-map int_cam01_img=front" in _calibrated_track(args, Path("b.urdf"))


# --- 2. native lines, empty and broken videos ---------------------------------------------------


@pytest.fixture(scope="module")
def video_take(clean_take, tmp_path_factory):
    """The tiny take as mp4 videos (OpenCV's mp4v), no masks, no empty scene."""
    out = tmp_path_factory.mktemp("videos") / "take"
    (out / "videos").mkdir(parents=True)
    shutil.copy(clean_take / "calibration.toml", out)
    for name in CAMERAS:
        writer = cv2.VideoWriter(
            str(out / "videos" / f"{name}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, SIZE
        )
        for path in sorted((clean_take / "images" / name).glob("*.png")):
            writer.write(cv2.imread(str(path)))
        writer.release()
    return out


@pytest.mark.parametrize("damage", ["empty", "truncated"])
def test_an_empty_or_truncated_video_is_one_line_naming_it_and_suggesting_cameras(
    video_take, clean_take, tmp_path, damage
):
    take = shutil.copytree(video_take, tmp_path / "take")
    video = take / "videos" / "cam2.mp4"
    data = video.read_bytes()
    video.write_bytes(b"" if damage == "empty" else data[: len(data) // 2])  # mp4v: its index is at the end
    run = _cli("track", take, "--init", clean_take / "truth.trc", "--out", tmp_path / "r", "--quiet")
    assert run.returncode == 2
    line = _one_error_line(run.stderr)  # FFmpeg's "moov atom not found" would be a second line
    detail = (
        "0 bytes (an empty file)" if damage == "empty" else f"not a readable video ({len(data) // 2} bytes"
    )
    assert f"{video}: {detail}" in line
    assert line.endswith("pass --cameras cam0,cam1 to leave cam2 out")


def test_a_corrupt_png_is_named_without_libpng_s_own_line(clean_take, tmp_path):
    take = shutil.copytree(clean_take, tmp_path / "take")
    path = take / "images" / "cam1" / "000000.png"
    data = bytearray(path.read_bytes())
    data[-20] ^= 0xFF  # inside the last IDAT chunk: its CRC fails
    path.write_bytes(bytes(data))
    run = _cli("track", take, "--init", take / "truth.trc", "--out", tmp_path / "r", "--quiet")
    line = _one_error_line(run.stderr)  # libpng's "libpng error: IDAT: CRC error" would be a second line
    assert f"{path}: not a decodable image (corrupt PNG: CRC error in its IDAT chunk)" in line


# --- 3. the flags, explained --------------------------------------------------------------------


def _documented_flags() -> dict[str, str]:
    """The flag table of docs/formats.md, "Frame flags": {flag: kind}."""
    text = (REPO / "docs" / "formats.md").read_text()
    section = text.split("### Frame flags", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `([^`]+)` \| (failure|note) \| (.+?) \| (.+?) \|$", section, flags=re.M)
    assert all(meaning.strip() and todo.strip() for _, _, meaning, todo in rows)
    return {flag: kind for flag, kind, _, _ in rows}


def _emitted_flags(path: Path) -> set[str]:
    """The flag strings a module adds to a frame's flags: constants appended or assigned to
    ``flags`` / ``problems`` / ``notes``, returned as a list, and the ``word:`` of f-strings there."""
    found: set[str] = set()

    def collect(node):
        for sub in ast.walk(node):
            if isinstance(sub, ast.JoinedStr) and isinstance(sub.values[0], ast.Constant):
                found.add(sub.values[0].value)
            elif isinstance(sub, ast.Constant) and isinstance(sub.value, str):
                found.add(sub.value)

    targets = {"flags", "problems", "notes"}
    for node in ast.walk(ast.parse(path.read_text())):
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr in ("append", "extend")
        ):
            if isinstance(node.func.value, ast.Name) and node.func.value.id in targets:
                collect(node)
        elif isinstance(node, (ast.Assign, ast.AugAssign)):
            names = node.targets if isinstance(node, ast.Assign) else [node.target]
            if any(isinstance(t, ast.Name) and t.id in targets for t in names):
                collect(node.value)
        elif isinstance(node, ast.Return) and isinstance(node.value, ast.List):
            collect(node.value)
    return found


def test_every_flag_the_code_writes_is_explained_in_formats_md():
    from tracker.io.flags import MEANINGS, NOTE_FLAGS, flag_key
    from tracker.io.results import FAILURE_FLAGS

    documented = _documented_flags()
    assert documented == {**{f: "failure" for f in FAILURE_FLAGS}, **{f: "note" for f in NOTE_FLAGS}}
    assert set(MEANINGS) == set(documented)
    emitted = set()
    for module in ("tracker/track/tracker.py", "tracker/pipeline/frame_loop.py"):
        emitted |= _emitted_flags(REPO / module)
    # f-string prefixes ("dropped:") stand for their family ("dropped:<camera>")
    keys = {flag_key(f + "x") if f.endswith(":") else f for f in emitted if re.fullmatch(r"[a-z_]+:?", f)}
    assert {"recovered", "refound:<limb>", "dropped:<camera>", "empty:<camera>", "mismatch"} <= keys
    assert keys <= set(documented), keys - set(documented)


def test_the_track_report_says_each_flag_in_plain_words_and_where_they_are_explained(
    clean_take, tmp_path, capsys
):
    take = shutil.copytree(clean_take, tmp_path / "take")
    cv2.imwrite(str(take / "masks" / "cam2" / "000001.png"), np.zeros(SIZE[::-1], np.uint8))  # no person
    assert _track(take, tmp_path / "r", "--silhouettes", "masks") == 0
    out = capsys.readouterr().out
    assert "empty:cam2 1 (cam2 showed no silhouette where the person was predicted)" in out
    assert 'every flag is explained in docs/formats.md, "Frame flags"' in out


# --- 4. overlays ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def result(clean_take, tmp_path_factory):
    out = tmp_path_factory.mktemp("result") / "r"
    assert _track(clean_take, out) == 0
    return out


def _near(image: np.ndarray, bgr, tol: int = 40) -> np.ndarray:
    return np.all(np.abs(image.astype(int) - np.array(bgr)) < tol, axis=2)


def test_a_sheet_has_a_legend_in_the_contours_colours(result, tmp_path):
    from viz.overlay import HIDDEN_BGR, VISIBLE_BGR

    assert main(["overlay", str(result), "--frame", "0", "--sheet", str(tmp_path / "s.png")]) == 0
    sheet = cv2.imread(str(tmp_path / "s.png"))
    assert sheet.shape[1] == 3 * SIZE[0] + 2 * 4 and sheet.shape[0] > SIZE[1]
    legend = sheet[SIZE[1] :]  # the band below the tiles
    assert _near(legend, VISIBLE_BGR).sum() > 20 and _near(legend, HIDDEN_BGR).sum() > 20
    assert (legend.mean(axis=2) < 100).sum() > 100  # its text
    assert (
        main(["overlay", str(result), "--frame", "0", "--sheet", str(tmp_path / "v.png"), "--no-hidden"]) == 0
    )
    assert not _near(cv2.imread(str(tmp_path / "v.png"))[SIZE[1] :], HIDDEN_BGR).any()  # only what is drawn


def test_contour_lines_grow_with_the_image():
    from tracker.body import Body
    from tracker.contours import extremal_contours
    from viz.overlay import contour_segments, draw_contours, line_width

    assert [line_width(h) for h in (120, 480, 1080, 2160)] == [1, 1, 3, 5]
    body = Body.from_urdf()
    rig = Rig.ring(1, SIZE)
    ink = []
    for factor in (1, 9):  # 160x120, 1440x1080
        scaled = rig.scaled(factor)
        con = extremal_contours(body, body.neutral(), scaled)
        blank = np.zeros((SIZE[1] * factor, SIZE[0] * factor, 3), np.uint8)
        drawn = draw_contours(blank, con, 0).any(axis=2).sum()
        segments = contour_segments(con, 0)[0]
        length = np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1).sum()
        ink.append(drawn / length)  # pixels per pixel of contour: the line's width
    assert ink[1] > 2.2 * ink[0], ink  # 3 px lines at 1080 rows against 1 px at 120


def test_the_default_sheet_of_an_hd_take_is_cut_around_the_body(clean_take, result, tmp_path):
    factor = 9  # 1440x1080
    take, res = tmp_path / "hd", tmp_path / "r"
    shutil.copytree(result, res)
    rig = Rig.load(clean_take / "calibration.toml").scaled(factor)
    take.mkdir()
    for folder in (take, res):
        rig.save(folder / "calibration.toml")
    for name in CAMERAS:
        (take / "images" / name).mkdir(parents=True)
        for path in sorted((clean_take / "images" / name).glob("*.png")):
            image = cv2.imread(str(path))
            cv2.imwrite(
                str(take / "images" / name / path.name), cv2.resize(image, None, fx=factor, fy=factor)
            )
    args = ["overlay", str(res), "--take", str(take), "--frame", "0", "--sheet"]
    assert main([*args, str(tmp_path / "s.png")]) == 0
    assert main([*args, str(tmp_path / "full.png"), "--full-frame"]) == 0
    sheet, full = (cv2.imread(str(tmp_path / f)) for f in ("s.png", "full.png"))
    assert full.shape[1] == 3 * SIZE[0] * factor + 2 * 4  # whole frames on request
    assert sheet.shape[0] < full.shape[0] and sheet.shape[1] < full.shape[1] / 3
    assert sheet.shape[1] == 3 * 360 + 2 * 4 and sheet.shape[0] < 800  # 360x600 tiles and the legend
    assert _near(sheet[:600], (60, 220, 60)).mean() > 0.01  # the body fills the tiles, not a corner


# --- 5. one OpenCV --------------------------------------------------------------------------------


def _opencv_distributions() -> dict[str, metadata.Distribution]:
    found = {}
    for dist in metadata.distributions():
        name = (dist.metadata["Name"] or "").lower()
        if name.startswith("opencv") and any(str(f).startswith("cv2/") for f in dist.files or ()):
            found[name] = dist
    return found


def test_cv2_is_one_opencv_version_with_what_the_tracker_needs():
    dists = _opencv_distributions()
    assert dists, "no distribution provides cv2"
    versions = {name: d.version for name, d in dists.items()}
    assert len(set(versions.values())) == 1, f"opencv wheels of different versions share cv2/: {versions}"
    assert next(iter(versions.values())).startswith(cv2.__version__ + "."), (cv2.__version__, versions)
    # the binary on disk is whole: it is one distribution's own file (they overwrite each other)
    records = {}
    for name, dist in dists.items():
        for f in dist.files or ():
            if str(f).startswith("cv2/cv2") and str(f).endswith(".so") and f.hash is not None:
                records[name] = f.hash.value
    on_disk = next(Path(cv2.__file__).parent.glob("cv2*.so"))
    digest = base64.urlsafe_b64encode(hashlib.sha256(on_disk.read_bytes()).digest()).rstrip(b"=").decode()
    assert digest in records.values(), f"{on_disk} is none of {sorted(records)}'s binary"
    used, optional = set(), set()
    for path in [*(REPO / "tracker").rglob("*.py"), *(REPO / "viz").rglob("*.py")]:
        text = path.read_text()
        used |= set(re.findall(r"\bcv2\.([A-Za-z_][A-Za-z0-9_]*)", text))
        optional |= set(re.findall(r"hasattr\(cv2, \"(\w+)\"\)", text))  # used where there
    missing = sorted(n for n in used - optional if not hasattr(cv2, n))
    assert not missing, f"cv2 {cv2.__version__} from {on_disk} lacks {missing}"


def test_the_video_extra_pins_both_opencv_wheels_to_one_version():
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    pins = {}
    for req in project["optional-dependencies"]["video"]:
        match = re.fullmatch(r"(opencv[a-z-]*)==([0-9.]+)", req.replace(" ", ""))
        if match:
            pins[match.group(1)] = match.group(2)
    assert set(pins) == {"opencv-contrib-python", "opencv-python-headless"}, project["optional-dependencies"][
        "video"
    ]
    assert len(set(pins.values())) == 1, pins
    assert any(d.startswith("opencv-python-headless") for d in project["dependencies"])
