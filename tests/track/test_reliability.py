"""Tracking through faults: dropped, corrupt and blank camera frames, empty views, every view
empty, lost track, and resuming an interrupted run exactly. One short synthetic take (walk,
6 cameras 320x240, 12 frames); each test damages a copy of it."""

from __future__ import annotations

import json
import shutil
import warnings
from dataclasses import replace

import cv2
import numpy as np
import pinocchio as pin
import pytest

from tracker.body import Body
from tracker.camera.rig import Rig
from tracker.evidence import EvidenceBuilder
from tracker.evidence.builder import build_evidence
from tracker.evidence.evidence import EvidenceOptions
from tracker.io.results import FAILURE_FLAGS, read_results
from tracker.io.take import open_take
from tracker.io.trc import read_trc
from tracker.pipeline.evaluation import evaluate_run
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import track_take
from tracker.synth.clip import shipped_clip, synthesise_take
from tracker.track.tracker import FrameRecord, Tracker, TrackerOptions

N_FRAMES = 12
SIZE = (320, 240)
#: At 320x240 a pixel is ~12 mm at the subject; the undamaged take tracks within ~6 mm.
TRACKED_MM = 30.0


@pytest.fixture(scope="module")
def clean_take(tmp_path_factory):
    out = tmp_path_factory.mktemp("take")
    synthesise_take(shipped_clip("walk"), out, cameras=6, size=SIZE, frames=N_FRAMES, seed=3)
    return out


@pytest.fixture
def take(clean_take, tmp_path):
    """A private copy of the take, to damage."""
    return shutil.copytree(clean_take, tmp_path / "take")


def _track(take, out, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        summary = track_take(take, out, init_trc=take / "truth.trc", **kw)
    return summary, [str(w.message) for w in caught]


def _errors_mm(out, take) -> np.ndarray:
    return evaluate_run(read_results(out), read_trc(take / "truth.trc")).per_frame_mm


def _flags(out) -> list[set[str]]:
    return [set(filter(None, r["flags"].split("|"))) for r in read_results(out).diagnostics]


def _assert_no_nan_anywhere(out) -> None:
    for name in ("q.csv", "keypoints.trc", "frames.csv"):
        text = (out / name).read_text().lower()
        assert "nan" not in text and "inf" not in text, name

    def reject(value):
        raise AssertionError(f"summary.json holds {value}")

    json.loads((out / "summary.json").read_text(), parse_constant=reject)
    res = read_results(out)
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.keypoints))


def _blank_mask(take, camera: str, frame: int) -> None:
    cv2.imwrite(str(take / "masks" / camera / f"{frame:06d}.png"), np.zeros(SIZE[::-1], np.uint8))


# --- a camera drops or corrupts frames mid-take ---------------------------------------------


def test_corrupt_truncated_and_missing_frames_mid_take_are_dropped_views(take, tmp_path):
    (take / "images" / "cam2" / "000005.png").write_bytes(b"\x89PNG but garbage")
    data = (take / "images" / "cam3" / "000007.png").read_bytes()
    (take / "images" / "cam3" / "000007.png").write_bytes(data[: len(data) // 3])
    (take / "images" / "cam1" / "000004.png").unlink()
    (take / "masks" / "cam1" / "000004.png").unlink()
    summary, messages = _track(take, tmp_path / "r")
    flags = _flags(tmp_path / "r")
    assert flags[4] == {"dropped:cam1"} and flags[5] == {"dropped:cam2"} and flags[7] == {"dropped:cam3"}
    # a dropped view is a note, not a failure: five views still fit the frame
    assert summary["flagged_frames"] == 0 and summary["frames"] == N_FRAMES
    rows = read_results(tmp_path / "r").diagnostics
    assert [int(rows[i]["n_views"]) for i in (4, 5, 7)] == [5, 5, 5]
    assert _errors_mm(tmp_path / "r", take).max() < TRACKED_MM
    # one warning per camera, naming the file
    assert any("cam2" in m and "000005.png" in m for m in messages)
    _assert_no_nan_anywhere(tmp_path / "r")


def test_a_truncated_video_mid_take_drops_its_last_frames(take, tmp_path):
    # cam0 as an MJPG video cut after 8 of its 12 frames (the container still claims 12)
    video = take / "videos" / "cam0.avi"
    video.parent.mkdir()
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30, SIZE)
    for i in range(N_FRAMES):
        writer.write(cv2.imread(str(take / "images" / "cam0" / f"{i:06d}.png")))
    writer.release()
    shutil.rmtree(take / "images" / "cam0")
    data = video.read_bytes()
    video.write_bytes(data[: int(len(data) * 0.7)])
    frames = open_take(take).frames
    claimed = len(frames)
    frames.close()
    if claimed != N_FRAMES:
        pytest.skip(f"this OpenCV build counts {claimed} frames in the cut video")
    summary, _ = _track(take, tmp_path / "r")
    flags = _flags(tmp_path / "r")
    dropped = [i for i, f in enumerate(flags) if "dropped:cam0" in f]
    assert dropped and dropped == list(range(dropped[0], N_FRAMES))  # from the cut to the end
    assert summary["flagged_frames"] == 0
    assert _errors_mm(tmp_path / "r", take).max() < TRACKED_MM


def test_a_corrupt_first_frame_is_an_error_naming_the_file(take, tmp_path):
    from tracker.errors import ImageReadError

    (take / "images" / "cam4" / "000000.png").write_bytes(b"not a png")
    with pytest.raises(ImageReadError, match=r"cam4[/\\]000000\.png: not a decodable image"):
        track_take(take, tmp_path / "r", init_trc=take / "truth.trc")


# --- views without a person -------------------------------------------------------------------


def test_blank_and_noise_frames_give_no_evidence_with_background_subtraction(take):
    frames = open_take(take).frames
    builder = EvidenceBuilder.from_take(frames, use_masks=False)
    model = builder.backgrounds["cam0"]
    image = frames.read(3)["cam0"]
    box = (60.0, 40.0, 200.0, 220.0)
    rng = np.random.default_rng(0)
    assert not build_evidence(image, model, box, camera="cam0").empty
    black = rng.integers(0, 3, image.shape).astype(np.uint8)  # a camera gone black (sensor noise)
    saturated = np.full_like(image, 255)
    noise = rng.integers(0, 256, image.shape).astype(np.uint8)
    for bad, reason in ((black, "blank"), (saturated, "blank"), (noise, "fills")):
        ev = build_evidence(bad, model, box, camera="cam0")
        assert ev.empty and reason in ev.reason
    frames.close()


def test_an_empty_silhouette_in_one_view_is_skipped_and_flagged_as_a_lost_view(take, tmp_path):
    for f in range(3, 9):
        _blank_mask(take, "cam0", f)
    summary, _ = _track(take, tmp_path / "r")
    rows = read_results(tmp_path / "r").diagnostics
    assert [int(r["n_views"]) for r in rows[3:9]] == [5] * 6
    # the frame is flagged "lost_view", and a note names the view that lost the person
    flagged = [i for i, f in enumerate(_flags(tmp_path / "r")) if f == {"empty:cam0", "lost_view"}]
    assert flagged == list(range(3, 9))
    assert summary["flagged_frames"] == 6 and summary["flag_counts"]["lost_view"] == 6
    assert _errors_mm(tmp_path / "r", take).max() < TRACKED_MM


def test_every_view_empty_for_some_frames_coasts_then_recovers(take, tmp_path):
    gap = range(5, 8)
    for f in gap:
        for c in range(6):
            _blank_mask(take, f"cam{c}", f)
    summary, _ = _track(take, tmp_path / "r")
    flags = _flags(tmp_path / "r")
    assert [i for i, f in enumerate(flags) if "no_evidence" in f] == list(gap)
    # the gap, and at most the first frame after it: tracked again from the whole images, its
    # right wrist is still 33 mm off at 320x240, which the silhouette test flags ("mismatch")
    # before the next frame re-finds the arm
    assert summary["flagged_frames"] - len(gap) in (0, 1)
    if summary["flagged_frames"] > len(gap):
        assert "mismatch" in flags[gap.stop]
    err = _errors_mm(tmp_path / "r", take)
    res = read_results(tmp_path / "r")
    # the gap carries the last pose forward with a decaying velocity (no NaN, no wild jump:
    # a keypoint moves less than the clip's fastest true step, 0.12 m per frame) ...
    step = np.linalg.norm(np.diff(res.keypoints[4 : gap.stop], axis=0), axis=2).max()
    assert step < 0.12
    # ... and the first frame with evidence again is tracked from the whole images
    assert err[gap.stop :].max() < TRACKED_MM
    _assert_no_nan_anywhere(tmp_path / "r")


# --- lost track ----------------------------------------------------------------------------


def test_a_diverged_fit_is_detected_and_recovered_from_the_last_good_pose(take):
    """The frame loop is knocked off: its previous output is replaced by a pose 0.5 m away
    with the arms thrown up, as a run of bad fits would leave it. The fit from there is
    flagged and the recovery from the last good pose gets the frame back."""
    body = Body.from_urdf(take / "truth_body.urdf")
    opened = open_take(take)
    rig, frames = opened.rig, opened.frames
    from tracker.io.qcsv import read_q_csv

    _, q_true, _ = read_q_csv(take / "truth_q.csv")
    builder = EvidenceBuilder.from_take(frames)

    def evidence(i, boxes):
        return builder.take_frame(frames, i, boxes, skip_unboxed=bool(boxes))

    def err_mm(q, i):
        return 1e3 * np.linalg.norm(body.keypoints(q) - body.keypoints(q_true[i]), axis=1).mean()

    tracker = Tracker(body, rig, q_true[0])
    for i in range(4):
        out = tracker.step(i, evidence)
        assert not out.failed
    knocked = q_true[3].copy()
    knocked[:2] += [0.4, 0.3]
    for name in ("shoulder_r_flexion", "shoulder_l_flexion"):
        knocked[7 + body.joint_names.index(name)] = 2.5
    tracker.restore(knocked[None], [FrameRecord(flags=("jump",))])
    plain = Tracker(body, rig, q_true[0], TrackerOptions(recover=False))
    plain.restore(np.array([q_true[2], knocked]), [FrameRecord(), FrameRecord(flags=("jump",))])
    lost = plain.step(4, evidence)
    out = tracker.step(4, evidence)
    assert err_mm(lost.q, 4) > 3 * TRACKED_MM  # without recovery the frame is lost ...
    assert "recovered" in out.flags and not out.failed  # ... with it, detected and recovered
    assert err_mm(out.q, 4) < TRACKED_MM
    frames.close()
    builder.close()


def test_keypoints_leaving_the_capture_volume_are_flagged(take):
    body = Body.from_urdf(take / "truth_body.urdf")
    rig = Rig.load(take / "calibration.toml")
    from tracker.io.qcsv import read_q_csv

    _, q_true, _ = read_q_csv(take / "truth_q.csv")
    tracker = Tracker(body, rig, q_true[0], TrackerOptions(recover=False))
    fit = replace(tracker.solver.fit(q_true[0], [None] * len(rig)), n_points=1000, rms_px=1.0)
    assert tracker.check(fit) == []
    far = q_true[0].copy()
    far[0] += 20.0  # 20 m away: seen by no camera
    assert tracker.check(replace(fit, q=far)) == ["outside_volume"]
    pinned = body.clip(q_true[0].copy())
    pinned[7:] = body.upper[7:]  # every joint at its upper limit
    assert "limits" in tracker.check(replace(fit, q=pinned))
    fit_nan = replace(fit, q=np.full_like(far, np.nan))
    assert tracker.check(fit_nan) == ["solver_error"]
    assert {"outside_volume", "limits", "solver_error"} <= set(FAILURE_FLAGS)


# --- resume ---------------------------------------------------------------------------------


class _Stop(Exception):
    pass


def _stop_after(k):
    def progress(outcome, total):
        if outcome.frame == k:
            raise _Stop

    return progress


def _same_result(a, b) -> None:
    """Two result folders hold the same run: every flag, view count and iteration count, and
    q / keypoints to 1e-9. Not bit for bit: OpenCV's precise distance transform is not
    bit-reproducible (the same image twice can differ by 1 float32 ulp, ~1e-5 px, depending
    on state left by earlier calls), which moves q by ~1e-12 after the break. Everything the
    tracker itself carries over a break is exact (a clean take resumes bit for bit)."""
    ra, rb = read_results(a), read_results(b)
    np.testing.assert_array_equal(ra.frames, rb.frames)
    np.testing.assert_allclose(ra.q, rb.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ra.keypoints, rb.keypoints, rtol=0, atol=1e-9)
    for da, db in zip(ra.diagnostics, rb.diagnostics, strict=True):
        for key in ("flags", "failed", "n_views", "iterations", "retried"):
            assert da[key] == db[key], key


@pytest.mark.parametrize("cut", ["clean", "mid_row"])
def test_resume_gives_the_same_result_as_an_unbroken_run(take, tmp_path, cut):
    for f in (5, 6):  # a no-evidence stretch across the break: the coasting state is restored
        for c in range(6):
            _blank_mask(take, f"cam{c}", f)
    whole, broken = tmp_path / "whole", tmp_path / "broken"
    _track(take, whole)
    with pytest.raises(_Stop):
        _track(take, broken, progress=_stop_after(6))
    if cut == "mid_row":  # killed while writing frame 7's q row: a row cut short
        with open(broken / "q.csv", "a") as f:
            f.write("7,0.2333,0.12")
    assert len(read_results(broken).frames) == 7
    summary, _ = _track(take, broken, resume=True)
    assert summary["resumed_from"] == 7 and summary["frames"] == N_FRAMES
    _same_result(whole, broken)
    assert not (broken / ".resume").exists()
    assert json.loads((whole / "summary.json").read_text())["flag_counts"] == summary["flag_counts"]


def test_resume_of_a_finished_run_changes_nothing(take, tmp_path):
    out = tmp_path / "r"
    _track(take, out, frames=6)
    before = (out / "q.csv").read_bytes()
    summary, _ = _track(take, out, frames=6, resume=True)
    assert summary["resumed_from"] == 6 and (out / "q.csv").read_bytes() == before


def test_resume_with_other_options_warns(take, tmp_path):
    out = tmp_path / "r"
    with pytest.raises(_Stop):
        _track(take, out, progress=_stop_after(2))
    _, messages = _track(
        take, out, resume=True, options=RunOptions(workers=3, evidence=EvidenceOptions(margin=30.0))
    )
    # the margin changes the evidence; who builds it (workers, look-ahead) changes no result
    assert any("differ" in m and "evidence.margin" in m and "workers" not in m for m in messages)


def test_velocity_coasting_decays(take):
    """Without evidence the prediction moves on with half the velocity each frame."""
    body = Body.from_urdf(take / "truth_body.urdf")
    rig = Rig.load(take / "calibration.toml")
    q0 = body.neutral()
    q0[2] = 1.0
    q1 = pin.integrate(body.model, q0, np.r_[0.1, np.zeros(body.nv - 1)])
    tracker = Tracker(body, rig, q0)
    tracker.restore(np.array([q0, q1]), [FrameRecord(), FrameRecord()])
    xs = [q1[0]]
    for i in range(3):
        out = tracker.step(i, lambda i, boxes: {})
        assert out.flags == ("no_evidence",)
        xs.append(out.q[0])
    np.testing.assert_allclose(np.diff(xs), [0.1, 0.05, 0.025], rtol=1e-9)


def test_an_arm_lost_from_its_silhouette_is_unexplained(take):
    """The reverse chamfer test: with both arms raised forward in the model while the image's
    arms hang down, the image arms' outline is far from every contour generator."""
    body = Body.from_urdf(take / "truth_body.urdf")
    opened = open_take(take)
    rig, frames = opened.rig, opened.frames
    from tracker.io.qcsv import read_q_csv

    _, q_true, _ = read_q_csv(take / "truth_q.csv")
    builder = EvidenceBuilder.from_take(frames)
    tracker = Tracker(body, rig, q_true[4])
    evidence = builder.take_frame(frames, 4, tracker.predicted_boxes(q_true[4]), skip_unboxed=True)
    per_camera = [evidence[n] for n in rig.names]
    wrong = q_true[4].copy()
    for side in "rl":
        wrong[7 + body.joint_names.index(f"shoulder_{side}_flexion")] = 1.5
        wrong[7 + body.joint_names.index(f"elbow_{side}_flexion")] = 1.5
    at_truth, lost = tracker.unexplained(q_true[4], per_camera), tracker.unexplained(wrong, per_camera)
    # measured 0.02 at the truth (what is left: the end caps, not drawn) and 0.20 arms lost
    assert at_truth < 0.05 and lost > 1.5 * TrackerOptions().unexplained_max
    fit = replace(tracker.solver.fit(q_true[4], per_camera, q_prior=q_true[4]), q=wrong)
    assert "unexplained" in tracker.check(fit, per_camera)
    frames.close()
    builder.close()


def test_the_library_path_of_the_example_resumes_tracking_after_blank_frames(take):
    """Every camera's images go black for two frames; the frame loop driven as
    examples/track_synthetic.py and bench/bench_tracking.py drive it (background subtraction,
    ``take_frame(..., skip_unboxed=True)``) coasts through them and tracks again from the
    whole images within two frames after (the evidence contract: no boxes = no prediction)."""
    from tracker.io.qcsv import read_q_csv

    blanks = (5, 6)
    for f in blanks:
        for c in range(6):
            cv2.imwrite(
                str(take / "images" / f"cam{c}" / f"{f:06d}.png"), np.zeros((*SIZE[::-1], 3), np.uint8)
            )
    body = Body.from_urdf(take / "truth_body.urdf")
    opened = open_take(take)
    rig, frames = opened.rig, opened.frames
    _, q_true, _ = read_q_csv(take / "truth_q.csv")
    builder = EvidenceBuilder.from_take(frames, use_masks=False)
    tracker = Tracker(body, rig, q_true[0])
    outcomes = [
        tracker.step(i, lambda f, boxes: builder.take_frame(frames, f, boxes, skip_unboxed=True))
        for i in range(N_FRAMES)
    ]
    frames.close()
    builder.close()
    without = [o.frame for o in outcomes if "no_evidence" in o.flags]
    assert without[:2] == list(blanks)
    # the first or second frame after the blanks has evidence again, and every later one
    back = next((i for i in range(blanks[-1] + 1, N_FRAMES) if "no_evidence" not in outcomes[i].flags), None)
    assert back is not None and back <= blanks[-1] + 2, f"no evidence in frames {without}"
    assert all(outcomes[i].n_views > 0 for i in range(back, N_FRAMES))
    err_mm = [
        1e3 * np.linalg.norm(o.keypoints - body.keypoints(q_true[o.frame]), axis=1).mean() for o in outcomes
    ]
    assert max(err_mm[back + 1 :]) < TRACKED_MM
