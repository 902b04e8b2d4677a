"""The fit's residuals of all views in one compiled call (``tracker.fit.residual_kernel``) against
the view-by-view NumPy path: the same values to the bit, and so the same fits."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tracker.body import Body
from tracker.evidence.builder import EvidenceBuilder
from tracker.evidence.evidence import Evidence
from tracker.fit.residual_kernel import ViewMaps
from tracker.fit.solver import FrameSolver, SolverOptions
from tracker.ik import initial_pose_from_trc
from tracker.io.take import open_take
from tracker.synth.clip import synthesise_take


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    """Frame 2 of a 3-camera walk (160x120): body, rig, the start pose, and its evidence with
    one view emptied (a view without evidence is skipped by both paths)."""
    take = tmp_path_factory.mktemp("residuals") / "walk"
    synthesise_take("walk", take, cameras=3, size=(160, 120), frames=3, seed=3)
    with open_take(take) as opened:
        rig = opened.rig
        builder = EvidenceBuilder.from_take(opened.frames, use_masks=False)
        evidence = builder.take_frame(opened.frames, 2)
        builder.close()
    body, q0 = initial_pose_from_trc(Body.from_urdf(), take / "truth.trc")
    per_camera = [evidence.get(name) for name in rig.names]
    assert all(e is not None and not e.empty for e in per_camera)
    return body, rig, q0, per_camera


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


@pytest.mark.parametrize("loss", ["huber", "truncated", "l2"])
def test_compiled_residuals_equal_the_numpy_path_to_the_bit(frame, loss):
    body, rig, q0, per_camera = frame
    rng = np.random.default_rng(5)
    # an empty view too: Evidence.none
    none = Evidence.none(per_camera[1].camera, per_camera[1].image_size, per_camera[1].roi, "test")
    for evidence in (per_camera, [per_camera[0], none, per_camera[2]], [per_camera[0], None, per_camera[2]]):
        maps = ViewMaps.of(evidence)
        assert maps is not None
        solver = FrameSolver(body, rig, SolverOptions(loss=loss, loss_scale=2.0))
        for _ in range(6):  # poses near and far: points on, off and beyond the maps
            q = q0.copy()
            q[:3] += rng.normal(0, 0.05, 3)
            q[7:] += rng.normal(0, 0.15, body.nv - 6)
            q = body.clip(q)
            ref = solver.evaluate(q, evidence, q0)
            out = solver.evaluate(q, evidence, q0, maps=maps)
            np.testing.assert_array_equal(out.used, ref.used)
            assert out.used.any() and not out.used.all()
            for a, b in ((out.r, ref.r), (out.grad, ref.grad), (out.weights, ref.weights)):
                np.testing.assert_array_equal(_bits(a), _bits(b))
            assert out.cost == ref.cost and out.data_cost == ref.data_cost


def test_compiled_residuals_give_the_same_fit(frame):
    body, rig, q0, per_camera = frame
    start = q0.copy()
    start[7:] += 0.05
    fits = [
        FrameSolver(body, rig, SolverOptions(compiled_residuals=c)).fit(start, per_camera)
        for c in (True, False)
    ]
    np.testing.assert_array_equal(fits[0].q, fits[1].q)
    assert fits[0].costs == fits[1].costs and fits[0].iterations == fits[1].iterations


def test_maps_that_the_kernel_does_not_read_fall_back_to_the_numpy_path(frame):
    body, rig, q0, per_camera = frame
    ev = per_camera[0]
    wide = replace(ev, chamfer=replace(ev.chamfer, distance=ev.chamfer.distance.astype(np.float64)))
    assert ViewMaps.of([wide, per_camera[1], per_camera[2]]) is None
    assert ViewMaps.of([]) is None
