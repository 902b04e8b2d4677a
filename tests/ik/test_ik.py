"""tracker.ik: exact recovery, joint limits, the shared clips' residuals, missing markers, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import NO_SHARED_MOTIONS
from conftest import SHARED_MOTIONS as MOTIONS

from tracker.errors import FormatError, TrackingError
from tracker.ik import calibrate_segments, fit_keypoints, fit_sequence, fit_subject, initial_configuration
from tracker.io.trc import read_trc

DATA = Path(__file__).resolve().parents[2] / "tracker" / "data"
CLIPS = ["walk", "run", "kick", "punch", "dance_a"]
#: The issue's target: mean keypoint residual of every frame of the walk, after scaling.
WALK_TARGET = 0.015  # metres


@pytest.fixture(scope="module")
def walk():
    return read_trc(DATA / "walk.trc")


@pytest.fixture(scope="module")
def walk_fit(body, walk):
    return fit_sequence(body, walk)


def model_targets(body, q):
    return dict(zip(body.keypoint_names, body.keypoints(q), strict=True))


def random_pose(body, rng, yaw=None):
    """A random in-limits configuration with a random heading (any yaw, not only near 0)."""
    q = body.random_configuration(rng)
    yaw = rng.uniform(-np.pi, np.pi) if yaw is None else yaw
    R = pin.exp3(np.array([0.0, 0.0, yaw])) @ pin.Quaternion(q[3:7]).matrix()
    q[3:7] = pin.Quaternion(R).coeffs()
    return q


# --- exactness ------------------------------------------------------------------------------
def test_fit_recovers_model_keypoints_from_a_perturbed_start(body):
    rng = np.random.default_rng(11)
    for _ in range(6):
        q_true = random_pose(body, rng)
        q0 = body.clip(pin.integrate(body.model, q_true, rng.normal(0.0, 0.1, body.nv)))
        # regularization=0: the prior would bias an exact fit by ~0.5 sqrt(lambda) x 0.1 rad.
        r = fit_keypoints(body, model_targets(body, q_true), q0, regularization=0.0)
        assert r.rms < 1e-6
        assert r.converged
        assert body.within_limits(r.q)
        assert r.used == body.keypoint_names and r.missing == ()


def test_cold_start_recovers_model_keypoints_for_any_heading(body):
    rng = np.random.default_rng(12)
    for yaw in (0.0, np.pi / 2, np.pi, -2.5, None, None, None, None):
        q_true = random_pose(body, rng, yaw)
        r = fit_keypoints(body, model_targets(body, q_true), regularization=0.0)
        assert r.rms < 1e-6, f"yaw {yaw}: rms {r.rms:.2e} m, worst {r.worst}"
        assert body.within_limits(r.q)


def test_initial_configuration_matches_pelvis_position_and_heading(body):
    rng = np.random.default_rng(13)
    q_true = random_pose(body, rng, yaw=2.8)
    q_true[7:] = 0.0  # straight spine: the pelvis frame is fixed by the hip axis and the neck
    targets = model_targets(body, q_true)
    q = initial_configuration(body, targets)
    np.testing.assert_allclose(body.keypoints(q)[:1], body.keypoints(q_true)[:1], atol=1e-12)
    np.testing.assert_allclose(
        pin.Quaternion(q[3:7]).matrix(), pin.Quaternion(q_true[3:7]).matrix(), atol=1e-9
    )


def test_default_prior_bias_is_below_its_bound(body):
    # Bias ~ 0.5 sqrt(lambda) |q_ref - q*| in the weakly seen directions: 0.5 * 1e-2 * 0.1 rad
    # = 0.5 mm at worst; typically a fifth of that.
    rng = np.random.default_rng(14)
    q_true = random_pose(body, rng)
    q0 = body.clip(pin.integrate(body.model, q_true, rng.normal(0.0, 0.1, body.nv)))
    r = fit_keypoints(body, model_targets(body, q_true), q0)
    assert 1e-7 < r.rms < 5e-4


def test_accepted_steps_decrease_the_cost_on_a_cold_start(body, walk):
    scaled = body.scaled(segments=calibrate_segments(walk))
    targets = walk.frame(7)
    # the whole descent from the pelvis placement with neutral joints ...
    r = fit_keypoints(scaled, targets, initial_configuration(scaled, targets))
    assert len(r.costs) > 3 and r.costs[0] > 10 * r.costs[-1]
    assert np.all(np.diff(r.costs) < 0)
    # ... and the last stage of the cold start
    r = fit_keypoints(scaled, targets)
    assert len(r.costs) > 1
    assert np.all(np.diff(r.costs) < 0)


def test_joint_limits_hold_when_the_targets_ask_for_more(body):
    q_true = body.neutral()
    elbow = 7 + body.joint_names.index("elbow_r_flexion")
    knee = 7 + body.joint_names.index("knee_l_flexion")
    q_true[elbow] = -0.6  # hyperextended elbow and knee: outside the limits
    q_true[knee] = -0.4
    r = fit_keypoints(body, model_targets(body, q_true), body.neutral(), regularization=0.0)
    assert body.within_limits(r.q, tol=0.0)
    assert r.q[elbow] == body.lower[elbow] and r.q[knee] == body.lower[knee]
    assert r.rms > 0.01  # it could not get there


# --- the shared clips -----------------------------------------------------------------------
def test_walk_mean_residual_within_15_mm_on_every_frame_after_scaling(walk_fit, walk):
    body, qs, results = walk_fit
    assert qs.shape == (walk.n_frames, body.nq)
    means = np.array([r.mean for r in results])
    assert np.all(means <= WALK_TARGET), f"frames over 15 mm: {np.flatnonzero(means > WALK_TARGET)}"
    assert all(body.within_limits(q) for q in qs)
    assert all(r.converged for r in results)


def test_fit_subject_gives_the_clip_segment_lengths(body, walk):
    measured = calibrate_segments(walk)
    # the clips' skeleton (shared/data/README.md)
    for key, length in {"thigh_r": 0.422, "shank_l": 0.410, "upper_arm_r": 0.275, "forearm_l": 0.259,
                        "hip_width": 0.170}.items():  # fmt: skip
        assert measured[key] == pytest.approx(length, abs=1e-3)
    scaled = fit_subject(body, walk, refine=0).segment_lengths()
    for key in ("thigh_r", "shank_l", "upper_arm_r", "forearm_l", "trunk", "hip_width", "shoulder_width"):
        assert scaled[key] == pytest.approx(measured[key], abs=1e-9)
    # refined: the shoulders are widened so that they are as wide as measured once the
    # clavicles raise them to the clip's shoulder height
    refined = fit_subject(body, walk).segment_lengths()
    assert refined["shoulder_width"] > measured["shoulder_width"] + 0.005
    assert refined["thigh_r"] == pytest.approx(measured["thigh_r"], abs=1e-6)


@pytest.mark.skipif(not MOTIONS.is_dir(), reason=NO_SHARED_MOTIONS)
def test_shared_clips_residuals_report(body):
    print("\nIK residuals after scaling (mean keypoint distance per frame, mm)")
    print(f"{'clip':8s} {'frames':>6s} {'mean':>6s} {'max':>6s}  worst keypoint (mean over frames)")
    for clip in CLIPS:
        path = MOTIONS / f"{clip}.trc"
        if not path.exists():
            continue
        scaled, qs, results = fit_sequence(body, path)
        means = np.array([r.mean for r in results])
        per_keypoint = {k: np.mean([r.residuals[k] for r in results]) for k in results[0].residuals}
        worst = max(per_keypoint, key=per_keypoint.get)
        print(f"{clip:8s} {len(results):6d} {means.mean() * 1e3:6.1f} {means.max() * 1e3:6.1f}  "
              f"{worst} {per_keypoint[worst] * 1e3:.1f}")  # fmt: skip
        assert all(scaled.within_limits(q) for q in qs)
        assert means.mean() < 0.02


# --- missing markers and bad input ----------------------------------------------------------
def test_missing_markers_are_fitted_without_and_named_in_a_warning(walk_fit, walk):
    body, qs, _ = walk_fit
    targets = walk.frame(5)
    targets["LWrist"] = np.full(3, np.nan)
    del targets["RBigToe"]
    targets["Nose"] = np.zeros(3)  # not a keypoint of the body: ignored, no warning
    with pytest.warns(UserWarning, match="LWrist") as record:
        r = fit_keypoints(body, targets, qs[4])
    assert "RBigToe" in str(record[0].message) and "Nose" not in str(record[0].message)
    assert set(r.missing) == {"LWrist", "RBigToe"}
    assert "LWrist" not in r.residuals and len(r.used) == len(body.keypoint_names) - 2
    assert r.mean < WALK_TARGET


def test_fit_sequence_warns_once_with_missing_marker_counts(body, walk, tmp_path):
    from tracker.io.trc import write_trc

    points = np.array(walk.points)
    points[2:5, walk.names.index("RElbow")] = np.nan
    path = tmp_path / "holes.trc"
    write_trc(path, walk.names, points, rate=walk.rate)
    with pytest.warns(UserWarning, match=r"RElbow \(3 frames\)"):
        _, qs, results = fit_sequence(body, path, frames=slice(0, 8))
    assert len(results) == 8 and qs.shape[0] == 8
    assert [("RElbow" in r.missing) for r in results] == [False, False, True, True, True, False, False, False]


def test_too_few_markers_raise_a_tracking_error(body, walk):
    targets = {k: v for k, v in walk.frame(0).items() if k in ("RHip", "LHip")}
    with pytest.raises(TrackingError, match="2 usable keypoint"):
        fit_keypoints(body, targets, warn=False)


def test_cold_start_without_pelvis_markers_raises_but_a_warm_start_fits(walk_fit, walk):
    body, qs, _ = walk_fit
    targets = walk.frame(3)
    targets["RHip"] = np.full(3, np.nan)
    with pytest.raises(TrackingError, match="RHip"):
        fit_keypoints(body, targets, warn=False)
    r = fit_keypoints(body, targets, qs[2], warn=False)
    assert r.mean < WALK_TARGET


def test_fit_sequence_names_the_frame_it_cannot_start_from(body, walk, tmp_path):
    from tracker.io.trc import write_trc

    points = np.array(walk.points)
    points[0, walk.names.index("LHip")] = np.nan
    path = tmp_path / "no_lhip.trc"
    write_trc(path, walk.names, points, rate=walk.rate)
    with pytest.raises(TrackingError, match=r"no_lhip\.trc: frame 0 \(Frame# 1\): .*LHip"):
        fit_sequence(body, path, scale=False)


def test_bad_arguments_raise_format_errors(body, walk):
    targets = walk.frame(0)
    with pytest.raises(FormatError, match="weight of 'Head'"):
        fit_keypoints(body, targets, weights={"Head": -1.0})
    with pytest.raises(FormatError, match="q0 must be"):
        fit_keypoints(body, targets, np.zeros(5))
    with pytest.raises(FormatError, match="target 'Neck'"):
        fit_keypoints(body, {**targets, "Neck": np.zeros(2)})
    with pytest.raises(FormatError, match="out of range"):
        fit_sequence(body, walk, frames=[0, 500])


def test_fit_sequence_frame_selection_and_cold_frames(body, walk_fit, walk):
    scaled = walk_fit[0]
    _, qs, results = fit_sequence(scaled, walk, scale=False, warm_start=False, frames=[10, -1])
    assert len(results) == 2
    assert all(r.mean <= WALK_TARGET for r in results)
    # without warm starts, a frame's fit does not depend on the frames before it
    _, qs_one, _ = fit_sequence(scaled, walk, scale=False, warm_start=False, frames=[-1])
    np.testing.assert_array_equal(qs_one[0], qs[1])
