"""Subject calibration: frame choice, recovery of radii and lengths on a take rendered with a
changed body, tracking with the calibrated body, and the commands."""

import json
import warnings

import numpy as np
import pytest

from tracker.body import Body
from tracker.camera.rig import Rig
from tracker.cli import main
from tracker.errors import OptionError
from tracker.fit.shape_fit import CalibrationOptions, choose_frames
from tracker.ik.subject import fit_sequence
from tracker.io.qcsv import read_q_csv
from tracker.io.trc import read_trc
from tracker.pipeline.calibrate_take import calibrate_take
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import calibration_start, track_take
from tracker.synth.clip import shipped_clip
from tracker.synth.scene import SynthOptions
from tracker.synth.subject import changed_body, shape_errors
from tracker.synth.writer import write_synthetic_take

FRAMES = 16


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    """A walk rendered on the clip-scaled body with radii changed by up to 20 % and lengths by
    up to 5 %, 4 cameras of 320 x 240 with masks."""
    trc = read_trc(shipped_clip("walk"))
    trc = trc.first(FRAMES)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        clip_body, _, _ = fit_sequence(Body.from_urdf(), trc, restart=None)
        true, _ = changed_body(clip_body, np.random.default_rng(2))
        _, qs, _ = fit_sequence(true, trc, scale=False, restart=None)
    out = tmp_path_factory.mktemp("shape") / "take"
    write_synthetic_take(out, true, qs, Rig.ring(4, (320, 240)), rate=trc.rate, options=SynthOptions(seed=2))
    return out, true, clip_body


@pytest.fixture(scope="module")
def calibrated(take):
    """From a wrong start: the body before the change (radii up to 20 % off, lengths up to 5 %),
    its poses by IK of truth.trc."""
    folder, _, start = take
    options = RunOptions(calibrate="off", scale=False)
    start_file = folder.parent / "start.urdf"
    start_file.write_text(start.description.xml)
    body, q0, source = calibration_start(folder, options, init_trc=folder / "truth.trc", urdf=start_file)
    cal = calibrate_take(folder, body, q0, options, source, init_trc=folder / "truth.trc",
                         calibration=CalibrationOptions(frames=6))  # fmt: skip
    return body, cal


def test_choose_frames_keeps_frame_zero_and_spreads_postures():
    qs = np.zeros((20, 41))
    qs[:, 7] = np.r_[np.zeros(10), np.ones(10)]  # two postures
    idx = choose_frames(qs, 2)
    assert idx[0] == 0 and qs[idx[1], 7] == 1


def test_calibration_options_refuse_bad_values():
    with pytest.raises(OptionError, match="CalibrationOptions.frames"):
        CalibrationOptions(frames=0)


def test_calibration_recovers_radii_and_lengths_from_a_wrong_start(take, calibrated):
    """The radii of every trunk and limb cone within 10 % and the lengths within 2.5 %. Feet and
    hands are left out of the radii: 4-8 px across here, one pixel of silhouette is 15 % of
    their radius. Lengths come mostly from the rulings' ends, which a chamfer term sees
    weakly: 2.5 % (1 cm on a thigh) is what these 320 x 240 images give."""
    _, true, _ = take
    start, cal = calibrated
    before, after = shape_errors(start, true), shape_errors(cal.result.body, true)
    big = [k for k in after["radii"] if not k.startswith(("foot", "hand"))]
    assert max(abs(after["radii"][k]) for k in big) < 0.10
    assert np.mean(np.abs(list(after["radii"].values()))) < 0.5 * np.mean(
        np.abs(list(before["radii"].values()))
    )
    assert max(abs(v) for v in after["lengths"].values()) < 0.025
    assert np.mean(cal.result.disagreement_after) < 0.3 * np.mean(cal.result.disagreement_before)


#: the keypoints the girth test scores: trunk, head and legs. In 4 views of 320 x 240 the hanging
#: arms swing between minima whatever the body (docs/results.md, capsules: the arms' floor is
#: ~28 mm on such takes), so their error over 8 frames is chance, 1-10 mm either way.
NOT_ARMS = ("Hip", "RHip", "RKnee", "RAnkle", "RBigToe", "LHip", "LKnee", "LAnkle", "LBigToe", "Neck", "Head")


def test_tracking_with_the_calibrated_body_beats_the_default_girth(take, calibrated, tmp_path):
    folder, _, _ = take
    truth = read_trc(folder / "truth.trc")
    errors = {}
    for name, options in (("start", RunOptions(calibrate="off")), ("calibrated", RunOptions(calibrate="on"))):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            track_take(folder, tmp_path / name, init_trc=folder / "truth.trc", options=options, frames=8)
        body = Body.from_urdf(tmp_path / name / "body.urdf")
        _, qs, _ = read_q_csv(tmp_path / name / "q.csv")
        idx = [body.keypoint_names.index(n) for n in truth.names if n in NOT_ARMS]
        ref = truth.points[: len(qs)][:, [truth.names.index(body.keypoint_names[i]) for i in idx]]
        est = np.stack([body.keypoints(q)[idx] for q in qs])
        errors[name] = np.linalg.norm(est - ref, axis=2).mean()
    assert errors["calibrated"] < errors["start"]
    report = json.loads((tmp_path / "calibrated" / "run.json").read_text())["calibration"]
    assert report["frames"][0] == 0 and "thigh.a" in report["factors"]
    assert np.mean(report["disagreement_after"]) < np.mean(report["disagreement_before"])
    assert "calibration" not in json.loads((tmp_path / "start" / "run.json").read_text())


def test_calibrate_command_writes_the_body_that_track_body_uses(take, tmp_path, capsys):
    folder, _, _ = take
    urdf = tmp_path / "subject.urdf"
    args = [
        "calibrate",
        str(folder),
        "--init",
        str(folder / "truth.trc"),
        "--out",
        str(urdf),
        "--frames",
        "0,5,10",
    ]
    assert main(args) == 0
    assert "silhouette disagreement" in capsys.readouterr().out
    subject = Body.from_urdf(urdf)
    args = ["track", str(folder), "--init", str(folder / "truth.trc"), "--body", str(urdf),
            "--out", str(tmp_path / "r"), "--frames", "2", "--quiet"]  # fmt: skip
    assert main(args) == 0
    used = Body.from_urdf(tmp_path / "r" / "body.urdf")
    assert [c.shape for c in used.cones] == [c.shape for c in subject.cones]
    q = used.neutral()
    assert np.allclose(used.keypoints(q), subject.keypoints(q))


def test_calibration_without_a_trc_takes_the_poses_from_a_short_track(take, tmp_path):
    """--init-q: no TRC to give the frames' poses, so the first frames are tracked first."""
    folder, _, _ = take
    _, qs, names = read_q_csv(folder / "truth_q.csv")
    from tracker.io.qcsv import write_q_csv

    write_q_csv(tmp_path / "q0.csv", qs[:1], names)
    options = RunOptions(calibrate="off")
    body, q0, source = calibration_start(folder, options, init_q=tmp_path / "q0.csv")
    cal = calibrate_take(folder, body, q0, options, source, calibration=CalibrationOptions(frames=4))
    assert len(cal.frames) == 4 and cal.frames[0] == 0
    assert np.mean(cal.result.disagreement_after) < np.mean(cal.result.disagreement_before)


class _SegmenterLike:
    """A take source that says it is the segmenter and records what the short track asks of
    it (its evidence is the take's masks)."""

    def __init__(self, inner):
        self.inner, self.rig, self.source, self.asked = inner, inner.rig, "segmenter", []

    def evidence(self, i, boxes=None, predicted=None, next_index=None):
        self.asked.append((i, boxes, predicted))
        return self.inner.evidence(i, boxes, next_index=next_index)


def test_short_track_runs_as_the_segmenter_run_does(take):
    """The short track that picks the calibration frames has the run's relaxed checks for the
    segmenter and gives it the predicted keypoints (its check that the person is the subject):
    without them the Pose2Sim demo's short track left the subject (docs/results.md)."""
    from tracker.body.keypoint_names import DETECTOR_NAMES
    from tracker.pipeline import calibrate_take as ct
    from tracker.track.segmenter_loop import SEGMENTER_UNEXPLAINED_MAX

    folder, true, _ = take
    _, qs, _ = read_q_csv(folder / "truth_q.csv")
    options = RunOptions(calibrate="off")
    inner = ct._Source(folder, options, "masks")
    try:
        src = _SegmenterLike(inner)
        assert ct._tracker(src, true, qs[0], options).options.unexplained_max == SEGMENTER_UNEXPLAINED_MAX
        outcomes = ct._tracked_outcomes(src, true, qs[0], options, 3)
    finally:
        inner.close()
    assert [o.frame for o in outcomes] == [0, 1, 2]
    for i, boxes, predicted in src.asked:
        assert boxes is not None, f"frame {i}: no predicted boxes"
        assert set(predicted) == set(src.rig.names)
        assert all(p.shape == (len(DETECTOR_NAMES), 2) for p in predicted.values())


def test_a_diverged_or_disagreeing_frame_is_not_a_calibration_start():
    from types import SimpleNamespace

    from tracker.pipeline.calibrate_take import MAX_CANDIDATE_DISAGREEMENT, _usable

    def outcome(flags=(), dis=0.1, fit=True):
        return SimpleNamespace(flags=flags, disagreement=dis, fit=object() if fit else None)

    assert _usable(outcome()) and _usable(outcome(("mismatch",)))
    assert not _usable(outcome(("jump",)))
    assert not _usable(outcome(dis=MAX_CANDIDATE_DISAGREEMENT + 0.01))
    assert not _usable(outcome(fit=False))


def test_the_automatic_start_poses_replace_the_short_track(take, tmp_path, monkeypatch):
    """Without a TRC, the automatic start's frames (their configurations fitted to the
    triangulated keypoints) are the candidates: no short track runs."""
    from tracker.pipeline import calibrate_take as ct

    folder, _, body = take  # the start: the body before its shape was changed
    _, qs, _ = read_q_csv(folder / "truth_q.csv")
    options = RunOptions(calibrate="off")

    def no_short_track(*args, **kwargs):
        raise AssertionError("the short track ran")

    monkeypatch.setattr(ct, "_tracked_outcomes", no_short_track)
    frames = np.array([0, 5, 10, 15])
    cal = calibrate_take(folder, body, qs[0], options, "masks", start_poses=(frames, qs[frames]),
                         calibration=CalibrationOptions(frames=3))  # fmt: skip
    assert set(cal.frames) <= set(frames) and cal.frames[0] == 0
    assert np.mean(cal.result.disagreement_after) < np.mean(cal.result.disagreement_before)
