"""Real-video path: silhouette source order and its errors, automatic start, segmenter evidence."""

from __future__ import annotations

import json
import shutil
import warnings

import numpy as np
import pytest

from tracker.body import Body
from tracker.body.keypoint_names import SWAP
from tracker.camera.rig import Rig
from tracker.errors import TrackingError
from tracker.evidence import segmenter
from tracker.evidence.roi import Roi
from tracker.evidence.segmented import keep_overlapping
from tracker.io.take import open_take
from tracker.io.trc import read_trc
from tracker.pipeline.options import RunOptions, silhouette_source
from tracker.pipeline.track_take import track_take
from tracker.synth.scene import SynthOptions
from tracker.synth.writer import write_synthetic_take

needs_video = pytest.mark.skipif(
    not segmenter.available(), reason='needs the segmenter: pip install -e ".[video]" (.ci/run installs it)'
)


@pytest.fixture(scope="module")
def small_take(tmp_path_factory):
    """3 cameras 160x120, 2 frames, masks and 3 empty-scene frames."""
    body = Body.from_urdf()
    rig = Rig.ring(3, (160, 120))
    qs = np.stack([body.neutral()] * 2)
    out = tmp_path_factory.mktemp("small") / "take"
    write_synthetic_take(out, body, qs, rig, rate=30, options=SynthOptions(background_frames=3))
    return out


def _source(folder, setting="auto", video=False):
    with open_take(folder) as opened:
        return silhouette_source(opened.frames, setting, video)


def test_source_order_masks_then_background_then_segmenter_then_temporal(small_take, tmp_path, monkeypatch):
    take = tmp_path / "t"
    shutil.copytree(small_take, take)
    assert _source(take) == "masks"
    shutil.rmtree(take / "masks")
    assert _source(take) == "background"
    shutil.rmtree(take / "background")
    monkeypatch.setattr(segmenter, "available", lambda: True)
    assert _source(take) == "segmenter"
    monkeypatch.setattr(segmenter, "available", lambda: False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _source(take) == "temporal"  # image folders: no warning
    with pytest.warns(UserWarning, match=r"background estimated over the take itself.*pip install"):
        assert _source(take, video=True) == "temporal"


def test_forced_source_the_take_lacks_names_the_cameras(small_take, tmp_path):
    take = tmp_path / "t"
    shutil.copytree(small_take, take)
    shutil.rmtree(take / "masks" / "cam1")
    with pytest.raises(TrackingError, match=r"--silhouettes masks: no masks/ for camera\(s\) cam1"):
        _source(take, "masks")
    shutil.rmtree(take / "background")
    with pytest.raises(
        TrackingError,
        match=r"--silhouettes background: no background/ frames for camera\(s\) cam0, cam1, cam2",
    ):
        _source(take, "background")


def test_segmenter_without_the_extra_is_one_line_with_the_install_command(small_take, monkeypatch):
    monkeypatch.setattr(segmenter, "available", lambda: False)
    with pytest.raises(segmenter.SegmenterUnavailable, match=r'pip install -e "\.\[video\]"') as info:
        _source(small_take, "segmenter")
    assert "\n" not in str(info.value)


def test_no_start_and_no_segmenter_says_how_to_start(small_take, tmp_path, monkeypatch):
    monkeypatch.setattr(segmenter, "available", lambda: False)
    with pytest.raises(
        TrackingError, match=r"--init.*automatic start needs the person segmenter: pip install"
    ):
        track_take(small_take, tmp_path / "r", options=RunOptions(silhouettes="masks"))


def test_run_json_records_the_source(small_take, tmp_path):
    trc = tmp_path / "init.trc"
    from tracker.io.trc import write_trc

    body = Body.from_urdf()
    write_trc(trc, body.keypoint_names, body.keypoints(body.neutral())[None], rate=30)
    track_take(small_take, tmp_path / "r", init_trc=trc, frames=1)
    assert json.loads((tmp_path / "r" / "run.json").read_text())["silhouettes"] == "masks"


def test_mask_parts_outside_the_predicted_box_are_dropped():
    mask = np.zeros((40, 60), np.uint8)
    mask[5:30, 5:15] = 255  # the subject
    mask[5:30, 40:55] = 255  # someone else in the crop
    kept = keep_overlapping(mask, Roi(100, 200, 160, 240), (100, 200, 120, 235))
    assert kept[10, 8] == 255 and kept[10, 45] == 0


@needs_video
def test_automatic_start_on_a_synthetic_take(tmp_path):
    """No --init: the first pose comes from detected keypoints, triangulated, then IK."""
    body = Body.from_urdf()
    trc = read_trc(Path_walk())
    from tracker.ik import fit_keypoints

    q = fit_keypoints(body, trc.frame(0)).q
    rig = Rig.ring(4, (640, 480))
    take = tmp_path / "take"
    write_synthetic_take(take, body, np.stack([q, q]), rig, rate=30, options=SynthOptions(clutter=10))
    summary = track_take(take, tmp_path / "r", frames=2, options=RunOptions(start_frames=2))
    assert summary["frames"] == 2
    from tracker.io.qcsv import read_q_csv

    _, qs, _ = read_q_csv(tmp_path / "r" / "q.csv")
    fitted = Body.from_urdf(tmp_path / "r" / "body.urdf")
    got = fitted.keypoints(qs[0])
    truth = body.keypoints(q)
    names = list(body.keypoint_names)
    mirror = [names.index(n.replace("R", "#", 1).replace("L", "R", 1).replace("#", "L", 1)) if n[0] in "RL" else i
              for i, n in enumerate(names)]  # fmt: skip
    # The rendered body has no face: the detector's nose, which fixes left and right for the
    # whole person on real video, is a guess here, so the start may be the mirror-image pose.
    err = min(np.linalg.norm(got - truth, axis=1), np.linalg.norm(got[mirror] - truth, axis=1), key=np.median)
    # The start is the detector's keypoints, which are not our joint centres (its hips are skin
    # landmarks; on this faceless cone body its elbows wander): measured 35-60 mm at the hips,
    # shoulders and knees, under 20 mm at the feet, after one frame of chamfer fit on the true
    # masks with the limb search. A wrong person, a mirrored start or no scaling bounds give
    # 100-600 mm.
    assert np.median(err) < 0.08, np.round(err, 3)
    assert max(err[names.index("RAnkle")], err[names.index("LAnkle")]) < 0.04


def Path_walk():
    from importlib import resources
    from pathlib import Path

    return Path(str(resources.files("tracker").joinpath("data", "walk.trc")))


@needs_video
def test_readme_real_video_command_runs_on_videos_without_masks(tmp_path, capsys):
    """The README's real-video command: `tracker track TAKE --out RESULT`, a folder of videos and a
    calibration, nothing else (no masks, no empty scene, no TRC): the segmenter gives the
    silhouettes, its keypoints the start and the keypoint term; the rate comes from the videos."""
    import cv2

    from tracker.cli import main

    body = Body.from_urdf()
    from tracker.ik import fit_keypoints

    q = fit_keypoints(body, read_trc(Path_walk()).frame(0)).q
    rig = Rig.ring(4, (640, 480))
    rendered = tmp_path / "rendered"
    write_synthetic_take(
        rendered, body, np.stack([q, q, q]), rig, rate=30, options=SynthOptions(clutter=10, masks=False)
    )
    take = tmp_path / "take"
    (take / "videos").mkdir(parents=True)
    shutil.copy(rendered / "calibration.toml", take / "calibration.toml")
    for name in rig.names:
        out = cv2.VideoWriter(
            str(take / "videos" / f"{name}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 60.0, (640, 480)
        )
        for i in range(3):
            out.write(cv2.imread(str(rendered / "images" / name / f"{i:06d}.png")))
        out.release()
    assert main(["track", str(take), "--out", str(tmp_path / "r"), "--quiet"]) == 0
    run = json.loads((tmp_path / "r" / "run.json").read_text())
    assert run["silhouettes"] == "segmenter"
    assert run.get("rate") == 60.0
    assert (tmp_path / "r" / "keypoints2d.csv").read_text().count("\n") > 4  # a header and detections


@pytest.fixture(scope="module")
def video_like_take(tmp_path_factory):
    """4 cameras 640x480, 5 frames of the walk, clutter, no masks, no empty scene."""
    from tracker.ik import fit_sequence

    trc = read_trc(Path_walk())
    trc = trc.first(5)
    body, qs, _ = fit_sequence(Body.from_urdf(), trc, restart=None)
    take = tmp_path_factory.mktemp("videolike") / "take"
    write_synthetic_take(
        take, body, qs, Rig.ring(4, (640, 480)), rate=30, options=SynthOptions(clutter=10, masks=False)
    )
    from tracker.io.trc import write_trc

    write_trc(take.parent / "init.trc", trc.names, trc.points[:1], rate=trc.rate)
    return take


@needs_video
def test_look_ahead_detections_give_the_same_result_serial_threaded_and_resumed(video_like_take, tmp_path):
    """The segmenter's look-ahead (frame i + 1 detected beside frame i's fit) is the same
    computation with 1 worker (deferred), 2 workers (in a thread) and across --resume."""
    init = video_like_take.parent / "init.trc"

    def run(out, workers, frames=None, resume=False):
        track_take(video_like_take, out, init_trc=None if resume else init, frames=frames, resume=resume,
                   options=RunOptions(workers=workers, silhouettes="segmenter", look_ahead=True, calibrate="off"))  # fmt: skip
        return (out / "q.csv").read_bytes()

    serial = run(tmp_path / "serial", 1)
    threaded = run(tmp_path / "threaded", 2)
    assert serial == threaded
    run(tmp_path / "resumed", 2, frames=3)
    assert run(tmp_path / "resumed", 2, resume=True) == threaded
    assert serial.count(b"\n") == 6  # header and five frames


@needs_video
def test_video_mode_detections_are_the_same_serial_and_threaded_and_image_mode_resumes_exactly(
    video_like_take, tmp_path
):
    """One video-mode model per camera, called in frame order, gives the same run with 1 or 2
    workers; with ``segmenter_video=False`` every detection is independent and --resume exact."""
    init = video_like_take.parent / "init.trc"

    def run(out, workers, video, frames=None, resume=False):
        options = RunOptions(workers=workers, silhouettes="segmenter", segmenter_video=video, calibrate="off")
        track_take(video_like_take, out, init_trc=None if resume else init, frames=frames, resume=resume,
                   options=options)  # fmt: skip
        return (out / "q.csv").read_bytes()

    assert run(tmp_path / "v1", 1, True) == run(tmp_path / "v2", 2, True)
    image = run(tmp_path / "i", 2, False)
    run(tmp_path / "ir", 2, False, frames=3)
    assert run(tmp_path / "ir", 2, False, resume=True) == image


@needs_video
def test_video_mode_finds_the_same_keypoints_as_image_mode(video_like_take):
    """The video mode's fixed square canvas maps back to the image like the image mode's crop."""
    with open_take(video_like_take) as opened:
        images = opened.frames.read(0)
    image = next(iter(images.values()))
    roi = Roi(210, 60, 450, 460)  # the person (x 250-390, y 115-410), with room around
    still = segmenter.MediaPipeSegmenter().detect(image, roi)
    video = segmenter.MediaPipeSegmenter(video=True).detect(image, roi)  # first call: detector too
    assert still is not None and video is not None
    ok = (still.confidence > 0.5) & (video.confidence > 0.5)
    assert ok.sum() >= 8
    # the same models on the same pixels; the padded canvas changes the detector's region a
    # little, and the landmarks move by 2-7 px on a 300 px tall person (this faceless body's
    # left and right are a coin toss: either labelling)
    offsets = [
        np.median(np.linalg.norm(still.keypoints[ok] - video.keypoints[order][ok], axis=1))
        for order in (np.arange(len(SWAP)), SWAP)
    ]
    assert min(offsets) < 0.03 * (still.box()[3] - still.box()[1])
    assert video.mask.shape == still.mask.shape == roi.shape
    inter = np.logical_and(still.mask > 0, video.mask > 0).sum()
    assert inter / max(np.logical_or(still.mask > 0, video.mask > 0).sum(), 1) > 0.8


def test_cameras_option_tracks_with_the_named_cameras_only(small_take, tmp_path):
    out = tmp_path / "r"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the left-out camera's frames are not "ignored" loudly
        track_take(small_take, out, init_trc=small_take / "truth.trc",
                   options=RunOptions(cameras=("cam2", "cam0")))  # fmt: skip
    assert json.loads((out / "run.json").read_text())["options"]["cameras"] == ["cam2", "cam0"]
    assert Rig.load(out / "calibration.toml").names == ("cam0", "cam2")  # the calibration's order
    from tracker.errors import OptionError

    with pytest.raises(
        OptionError, match=r"--cameras must be cameras of calibration.toml \(cam0, cam1, cam2\), got 'cam9'"
    ):
        track_take(small_take, tmp_path / "x", init_trc=small_take / "truth.trc",
                   options=RunOptions(cameras=("cam0", "cam9")))  # fmt: skip
    with pytest.raises(OptionError, match="two or more different camera names"):
        open_take(small_take, cameras=("cam0",))
    with pytest.raises(OptionError, match="RunOptions.cameras must be a sequence of camera names"):
        RunOptions(cameras="cam0,cam1")
    with pytest.raises(OptionError, match="RunOptions.subject_near must be three finite numbers"):
        RunOptions(subject_near=(0.0, 1.0))


def test_cli_cameras_and_subject_near_are_checked_before_any_work(small_take, tmp_path, capsys):
    from tracker.cli import main

    for flag, value, message in (
        ("--cameras", "cam0", "two or more camera names separated by commas, got 'cam0'"),
        ("--subject-near", "1,2", "three numbers x,y,z in metres, got '1,2'"),
    ):
        with pytest.raises(SystemExit) as info:
            main(["track", str(small_take), "--out", str(tmp_path / "r"), flag, value])
        assert info.value.code == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


@needs_video
@pytest.mark.parametrize("start", ["init", "auto"])
def test_a_segmenter_run_closes_every_model_it_made(video_like_take, tmp_path, monkeypatch, start):
    """Each MediaPipe graph holds ~100 MB and its threads: a run closes all it made (the
    automatic start's, the calibration's, the loop's), or a batch worker's memory grows by
    ~0.6 GB a take (measured before the models were closed)."""
    made = []
    original = segmenter.MediaPipeSegmenter.__init__

    def recording(self, *args, **kwargs):
        original(self, *args, **kwargs)
        made.append(self)

    monkeypatch.setattr(segmenter.MediaPipeSegmenter, "__init__", recording)
    init = video_like_take.parent / "init.trc" if start == "init" else None
    track_take(video_like_take, tmp_path / "out", init_trc=init, frames=2,
               options=RunOptions(workers=2, silhouettes="segmenter"))  # fmt: skip
    assert made and all(m._pose is None for m in made), [m._pose is None for m in made]
