"""``tracker view`` / ``tracker overlay`` on a small take and result, and the run plots."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

pytest.importorskip("meshcat", reason="meshcat is the viz extra: pip install 'tracker[viz]'")
pytest.importorskip("matplotlib", reason="matplotlib is the viz extra: pip install 'tracker[viz]'")

from tracker.body import Body  # noqa: E402
from tracker.camera.rig import Rig  # noqa: E402
from tracker.cli import main  # noqa: E402
from tracker.io.results import ResultWriter, read_results  # noqa: E402
from tracker.pipeline.evaluation import evaluate_run  # noqa: E402
from tracker.synth import SynthOptions, write_synthetic_take  # noqa: E402
from viz.plots import plot_run, run_figure  # noqa: E402

SIZE = (160, 120)
FRAMES = 3


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """A 3-camera, 3-frame synthetic take and a result whose q is the truth (as a perfect run)."""
    root = tmp_path_factory.mktemp("viz_cli")
    body = Body.from_urdf(None)
    rng = np.random.default_rng(5)
    qs = np.stack([body.neutral()] * FRAMES)
    qs[:, 0] = np.linspace(0, 0.1, FRAMES)
    qs[:, 7:] = np.clip(qs[:, 7:] + rng.normal(0, 0.1, (FRAMES, body.nq - 7)), body.lower[7:], body.upper[7:])
    rig = Rig.ring(3, SIZE)
    take = root / "take"
    write_synthetic_take(take, body, qs, rig, rate=30.0, options=SynthOptions(seed=0, background_frames=1))
    result = root / "result"
    with ResultWriter(result, body.joint_names, body.keypoint_names, 30.0) as w:
        for i, q in enumerate(qs):
            w.write(
                i, q, body.keypoints(q), dict(iterations=3 + i, rms_px=0.8 + 0.1 * i, failed=i == 2, flags="")
            )
        w.write_summary({"frames": FRAMES, "take": str(take)})
    (result / "body.urdf").write_text(body.description.xml)
    rig.save(result / "calibration.toml")
    return take, result


def test_view_writes_a_page_with_the_motion_and_its_ghost(tmp_path, folders, capsys):
    _, result = folders
    assert main(["view", str(result), "--html", str(tmp_path / "v.html")]) == 0
    out = capsys.readouterr().out
    assert "3 frames" in out and "ghost" in out
    html = (tmp_path / "v.html").read_text()
    assert html.count("data:application/octet-binary;base64,") > 40  # parts, cameras, grid, animation


def test_overlay_sheet_tiles_every_camera(tmp_path, folders, capsys):
    _, result = folders
    assert main(["overlay", str(result), "--frame", "1", "--sheet", str(tmp_path / "s.png")]) == 0
    sheet = cv2.imread(str(tmp_path / "s.png"))
    # 3 cameras in one row, 4 px gaps, the legend below (issue 27)
    assert sheet.shape[1:] == (3 * SIZE[0] + 2 * 4, 3) and sheet.shape[0] > SIZE[1]
    green = np.all(np.abs(sheet.astype(int) - (60, 220, 60)) < 40, axis=2)
    assert green.sum() > 100  # contours drawn
    crop = tmp_path / "c.png"
    assert main(["overlay", str(result), "--frame", "0", "--sheet", str(crop), "--crop", "60x90"]) == 0
    cropped = cv2.imread(str(crop))
    assert cropped.shape[1:] == (3 * 60 + 2 * 4, 3) and cropped.shape[0] > 90


def test_overlay_video_of_one_camera(tmp_path, folders):
    take, result = folders
    out = tmp_path / "o.avi"
    assert main(["overlay", str(result), "--camera", "cam1", "--out", str(out), "--take", str(take)]) == 0
    cap = cv2.VideoCapture(str(out))
    n, shape = 0, None
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        n, shape = n + 1, frame.shape
    cap.release()
    assert n == FRAMES and shape == (SIZE[1], SIZE[0], 3)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--camera", "nope", "--out", "x.avi"], "no camera 'nope'; cameras: cam0, cam1, cam2"),
        (["--frame", "7", "--sheet", "x.png"], "frame 7 was not tracked; tracked frames 0-2"),
        (["--camera", "cam0", "--out", "x.gif"], "--out must end in one of"),
        ([], "give --out FILE"),
    ],
)
def test_overlay_bad_input_is_one_line_naming_it(tmp_path, folders, capsys, argv, message):
    _, result = folders
    argv = [a if not a.startswith("x.") else str(tmp_path / a) for a in argv]
    assert main(["overlay", str(result), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_overlay_without_a_known_take_says_to_give_one(tmp_path, folders, capsys):
    _, result = folders
    moved = tmp_path / "result"
    moved.mkdir()
    for f in result.iterdir():
        (moved / f.name).write_bytes(f.read_bytes())
    (moved / "summary.json").write_text(json.dumps({"frames": FRAMES, "take": str(tmp_path / "gone")}))
    assert main(["overlay", str(moved), "--sheet", str(tmp_path / "s.png")]) == 2
    assert "--take" in capsys.readouterr().err


def test_plot_run_writes_a_labelled_figure(tmp_path, folders):
    take, result = folders
    from tracker.io.qcsv import read_q_csv
    from tracker.io.trc import read_trc

    results = read_results(result)
    ev = evaluate_run(results, read_trc(take / "truth.trc"), read_q_csv(take / "truth_q.csv"))
    fig = run_figure(results, ev)
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels == ["RMS chamfer distance [px]", "iterations [per frame]", "MPJPE [mm]"]
    assert fig.axes[-1].get_xlabel() == "frame"
    assert "1 flagged" in fig.axes[0].get_title()
    np.testing.assert_allclose(fig.axes[0].lines[0].get_ydata(), [0.8, 0.9, 1.0])
    paths = plot_run(results, None, tmp_path / "plots")
    image = cv2.imread(str(paths[0]))
    assert paths[0].name == "tracking.png" and image.shape[1] == 800 and image.std() > 5
    assert len(run_figure(results, None).axes) == 2  # no truth, no MPJPE panel


def test_live_view_serves_the_page_and_stops_its_server_on_sigterm(folders):
    import re
    import signal
    import subprocess
    import sys
    import urllib.error
    import urllib.request

    _, result = folders
    proc = subprocess.Popen(
        [sys.executable, "-m", "tracker.cli", "view", str(result)], stdout=subprocess.PIPE, text=True
    )
    try:
        line = proc.stdout.readline()
        match = re.search(r"(http://127\.0\.0\.1:\d+/static/)", line)
        assert match, line
        with urllib.request.urlopen(match.group(1), timeout=10) as page:
            assert page.status == 200 and b"meshcat" in page.read().lower()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
    with pytest.raises(urllib.error.URLError):  # the meshcat server went with it
        urllib.request.urlopen(match.group(1), timeout=5)


def test_overlay_sheet_of_cameras_of_mixed_sizes(tmp_path):
    """A portrait camera beside landscape ones (real rigs mix them): the sheet takes both."""
    body = Body.from_urdf(None)
    ring = Rig.ring(2, SIZE)
    portrait = ring.cameras[1]
    K = portrait.K.copy()
    K[0, 2], K[1, 2] = (SIZE[1] - 1) / 2, (SIZE[0] - 1) / 2
    from tracker.camera import Camera

    rig = Rig((ring.cameras[0], Camera("tall", K, portrait.dist, portrait.R, portrait.t, (SIZE[1], SIZE[0]))))
    qs = np.stack([body.neutral()] * 2)
    take = tmp_path / "take"
    write_synthetic_take(take, body, qs, rig, rate=30.0, options=SynthOptions(seed=0))
    result = tmp_path / "result"
    with ResultWriter(result, body.joint_names, body.keypoint_names, 30.0) as w:
        for i, q in enumerate(qs):
            w.write(i, q, body.keypoints(q), dict(iterations=1, rms_px=1.0, failed=False, flags=""))
        w.write_summary({"frames": 2, "take": str(take)})
    (result / "body.urdf").write_text(body.description.xml)
    rig.save(result / "calibration.toml")
    assert main(["overlay", str(result), "--frame", "0", "--sheet", str(tmp_path / "s.png")]) == 0
    sheet = cv2.imread(str(tmp_path / "s.png"))
    # cells of the largest width and height, the legend below
    assert sheet.shape[1:] == (2 * SIZE[0] + 4, 3) and sheet.shape[0] > SIZE[0]
