"""The tracker end to end on a short synthetic take, and the solver's guarantees."""

import numpy as np
import pinocchio as pin
import pytest

from tracker.body import Body
from tracker.camera.rig import Rig
from tracker.errors import TrackingError
from tracker.evidence.builder import EvidenceBuilder
from tracker.fit.solver import FrameSolver, SolverOptions
from tracker.io.qcsv import q_names, read_q_csv, write_q_csv
from tracker.io.results import read_results
from tracker.io.take import open_take
from tracker.io.trc import read_trc
from tracker.pipeline.evaluation import evaluate_run
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import track_take
from tracker.synth.clip import shipped_clip, synthesise_take

N_FRAMES = 6


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    """Six frames of the shipped walk, 6 cameras 400x300, noise on."""
    out = tmp_path_factory.mktemp("take")
    synthesise_take(shipped_clip("walk"), out, cameras=6, size=(400, 300), frames=N_FRAMES, seed=1)
    return out


@pytest.fixture(scope="module")
def truth(take):
    body = Body.from_urdf(take / "truth_body.urdf")
    _, q, _ = read_q_csv(take / "truth_q.csv")
    return body, q


def _perturbed(body, q, rng, angle=0.06, shift=0.02):
    dv = np.concatenate(
        [rng.normal(0, shift, 3), rng.normal(0, angle / 2, 3), rng.normal(0, angle, body.nv - 6)]
    )
    return body.clip(pin.integrate(body.model, q, dv))


def test_tracker_recovers_the_truth_from_a_perturbed_start(take, truth, tmp_path):
    body, q_true = truth
    q0 = _perturbed(body, q_true[0], np.random.default_rng(0))
    init = tmp_path / "init_q.csv"
    write_q_csv(init, q0, q_names(body.joint_names))
    start_mm = 1e3 * np.linalg.norm(body.keypoints(q0) - body.keypoints(q_true[0]), axis=1).mean()
    track_take(take, tmp_path / "result", init_q=init, body=body)
    ev = evaluate_run(
        read_results(tmp_path / "result"), read_trc(take / "truth.trc"), read_q_csv(take / "truth_q.csv")
    )
    assert start_mm > 30  # the start is really off
    # background subtraction on noisy 400x300 images (a pixel is ~6 mm at the subject): the
    # first frame converges from ~36 mm, every frame ends within 8 mm (measured: 2-4 mm)
    assert ev.per_frame_mm.max() < 8
    assert ev.rms_px < 1.5
    assert ev.flagged_frames == 0
    # every frame's silhouettes agree (a good fit reads ~0.3%; > 3% would be "mismatch")
    assert ev.disagreement is not None and 0 <= ev.disagreement < 0.02
    assert ev.refound_frames == 0 and "disagreement" in ev.table()


def test_tracking_from_the_init_trc_scales_the_body_and_respects_limits(take, tmp_path):
    summary = track_take(take, tmp_path / "r", init_trc=take / "truth.trc")
    res = read_results(tmp_path / "r")
    body = Body.from_urdf(tmp_path / "r" / "body.urdf")
    assert summary["frames"] == N_FRAMES
    assert len(res.frames) == N_FRAMES
    assert all(body.within_limits(q) for q in res.q)
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.keypoints))
    ev = evaluate_run(res, read_trc(take / "truth.trc"))
    assert ev.mpjpe_mm < 15


def test_an_interrupted_run_leaves_complete_rows_for_every_finished_frame(take, truth, tmp_path):
    body, q_true = truth
    init = tmp_path / "q0.csv"
    write_q_csv(init, q_true[0], q_names(body.joint_names))

    def crash(outcome, total):
        if outcome.frame == 2:
            raise RuntimeError("simulated crash")

    with pytest.raises(RuntimeError, match="simulated"):
        track_take(take, tmp_path / "r", init_q=init, body=body, progress=crash)
    res = read_results(tmp_path / "r")
    assert list(res.frames) == [0, 1, 2]
    assert res.keypoints.shape == (3, len(body.keypoint_names), 3)
    assert len(res.diagnostics) == 3
    assert read_trc(tmp_path / "r" / "keypoints.trc").points.shape[0] == 3


def _frame_solver(take, body, frame, options):
    opened = open_take(take)
    rig, frames = opened.rig, opened.frames
    builder = EvidenceBuilder.from_take(frames, use_masks=False)
    ev = builder.take_frame(frames, frame)
    return FrameSolver(body, rig, options), [ev[n] for n in rig.names]


def test_accepted_levenberg_marquardt_steps_decrease_the_cost(take, truth):
    body, q_true = truth
    solver, evidence = _frame_solver(take, body, 3, SolverOptions(max_iter=15))
    q0 = _perturbed(body, q_true[3], np.random.default_rng(4))
    fit = solver.fit(q0, evidence)
    costs = np.array(fit.costs)
    assert len(costs) >= 3
    assert np.all(np.diff(costs) < 0)
    assert body.within_limits(fit.q)


def test_gauss_newton_and_no_sliding_also_converge(take, truth):
    body, q_true = truth
    for options in (SolverOptions(method="gn"), SolverOptions(sliding=False)):
        solver, evidence = _frame_solver(take, body, 2, options)
        q0 = _perturbed(body, q_true[2], np.random.default_rng(5), angle=0.03, shift=0.01)
        fit = solver.fit(q0, evidence)
        err = 1e3 * np.linalg.norm(body.keypoints(fit.q) - body.keypoints(q_true[2]), axis=1).mean()
        assert err < 10, options


def test_bounded_step_is_the_box_constrained_optimum():
    import casadi as ca

    body = Body.from_urdf()
    solver = FrameSolver(body, Rig.ring(2, (64, 48)))
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = body.random_configuration(rng, 0.9)
        j = rng.choice(34, 6, replace=False)  # some joints exactly on a bound
        q[7 + j] = np.where(rng.random(6) < 0.5, body.lower[7 + j], body.upper[7 + j])
        M = rng.normal(size=(60, body.nv))
        A = M.T @ M + 1e-3 * np.eye(body.nv)
        g = rng.normal(0, 5, body.nv)
        dv = solver.bounded_step(A, g, q)
        q_new = pin.integrate(body.model, q, dv)
        assert body.within_limits(q_new, tol=1e-12)

        def model_cost(d, A=A, g=g):
            return 0.5 * d @ A @ d + g @ d

        free = np.linalg.solve(A, -g)
        clipped = np.clip(
            free, solver._lower_v - np.r_[np.zeros(6), q[7:]], solver._upper_v - np.r_[np.zeros(6), q[7:]]
        )
        assert model_cost(dv) <= model_cost(clipped) + 1e-9
        assert model_cost(dv) < 0  # a descent step
        # the optimum of the same QP by casadi's qpOASES (an independent solver)
        lo = np.where(np.isfinite(solver._lower_v), solver._lower_v - np.r_[np.zeros(6), q[7:]], -1e20)
        hi = np.where(np.isfinite(solver._upper_v), solver._upper_v - np.r_[np.zeros(6), q[7:]], 1e20)
        qp = ca.conic("qp", "qpoases", {"h": ca.DM.ones(body.nv, body.nv).sparsity()}, {"printLevel": "none"})
        ref = np.asarray(qp(h=ca.DM(A), g=ca.DM(g), lbx=ca.DM(lo), ubx=ca.DM(hi))["x"]).ravel()
        assert model_cost(dv) <= model_cost(ref) + 1e-9 * abs(model_cost(ref))


def test_fit_rejects_a_bad_start(truth):
    body, _ = truth
    solver = FrameSolver(body, Rig.ring(2, (64, 48)))
    with pytest.raises(TrackingError, match="q0"):
        solver.fit(np.full(body.nq, np.nan), [None, None])
    with pytest.raises(TrackingError, match="evidence"):
        solver.fit(body.neutral(), [None])


def test_tracking_at_half_resolution_uses_scaled_cameras_and_stays_accurate(take, truth, tmp_path):
    body, q_true = truth
    init = tmp_path / "q0.csv"
    write_q_csv(init, q_true[0], q_names(body.joint_names))
    options = RunOptions(image_scale=0.5)
    summary = track_take(take, tmp_path / "half", init_q=init, body=body, options=options, frames=3)
    res = read_results(tmp_path / "half")
    ev = evaluate_run(res, read_trc(take / "truth.trc"))
    assert summary["frames"] == 3
    # 200x150 images: a pixel is ~1.2 cm at the subject, so a few mm more than full size
    assert ev.mpjpe_mm < 12
    assert Rig.load(tmp_path / "half" / "calibration.toml") == Rig.load(take / "calibration.toml")
    with pytest.raises(TrackingError, match="image_scale"):
        track_take(take, tmp_path / "bad", init_q=init, body=body, options=RunOptions(image_scale=2.0))
