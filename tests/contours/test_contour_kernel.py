"""The compiled contour pass (tracker.contours.kernel) against the NumPy reference."""

import numpy as np
import pytest
from conftest import random_rig

from tracker.body.cone import ray_cone_hits
from tracker.camera import Camera
from tracker.camera.rig import Rig
from tracker.contours import extremal_contours
from tracker.contours.kernel import ray_cone_hits_compiled
from tracker.errors import OptionError

FIELDS = ("points", "points_world", "normals", "local_jacobian")
INDEX_FIELDS = ("camera", "cone", "line", "visible")


def assert_same_contours(fast, ref):
    assert fast.counts == ref.counts
    for name in INDEX_FIELDS:
        assert np.array_equal(getattr(fast, name), getattr(ref, name)), name
    for name in FIELDS:
        a, b = getattr(fast, name), getattr(ref, name)
        assert a.shape == b.shape, name
        # same formulas in another order of operations: round-off only (values up to ~1e4 px/m)
        scale = max(1.0, float(np.abs(b).max()))
        assert np.abs(a - b).max() <= 1e-10 * scale, name


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("sliding", [True, False])
def test_compiled_contours_equal_the_numpy_reference_on_random_poses_and_distorted_cameras(
    body, seed, sliding
):
    rng = np.random.default_rng(100 + seed)
    rig = random_rig(rng, n=5, size=(640, 480))
    q = body.random_configuration(rng, 0.6)
    hidden = 0
    for visibility in (True, False):
        kwargs = dict(samples_per_line=int(rng.integers(3, 25)), sliding=sliding, visibility=visibility)
        ref = extremal_contours(body, q, rig, backend="numpy", **kwargs)
        fast = extremal_contours(body, q, rig, backend="numba", **kwargs)
        assert len(ref) > 500
        assert_same_contours(fast, ref)
        hidden += int(np.count_nonzero(~ref.visible))
    assert hidden > 0  # the visibility flags were tested on both values


def test_compiled_contours_equal_the_reference_when_pairs_are_dropped(body):
    # a camera inside the torso, one almost tangent to a clavicle, one that sees the head only
    q = body.neutral()
    R, t = body.cone_poses(q)
    names = [c.name for c in body.cones]
    torso, clav = names.index("torso"), names.index("clavicle_r")
    inside = t[torso] + R[torso] @ np.array([0, 0, 0.1])
    a = body.cones[clav].shape.a
    tangent = t[clav] + R[clav] @ np.array([a * 1.0005, 0, 2.0])
    rig = Rig(
        (
            Camera.look_at("in", inside, inside + np.array([1.0, 0, 0]), (320, 240), 60.0),
            Camera.look_at("tan", tangent, t[clav], (320, 240), 60.0),
            Camera.look_at("tight", (4.0, 0, 1.5), (0, 0, 1.5), (160, 120), 20.0),
        )
    )
    ref = extremal_contours(body, q, rig, backend="numpy")
    fast = extremal_contours(body, q, rig, backend="numba")
    assert ref.counts.inside >= 1 and ref.counts.tangent >= 1
    assert_same_contours(fast, ref)


def test_compiled_ray_cone_hits_equal_the_reference(body):
    rng = np.random.default_rng(4)
    n = 2000
    idx = rng.integers(0, len(body.cones), n)
    p = body.cone_params.take(idx)
    o = rng.normal(0, 0.4, (n, 3))
    # aimed near the cone's axis (about half hit), some of them parallel to the caps
    target = np.stack([rng.normal(0, p.a), rng.normal(0, p.b), rng.uniform(p.z1, p.z2)], axis=1)
    d = target - o
    d[::7, 2] = 0.0
    ref = ray_cone_hits(o, d, p)
    fast = ray_cone_hits_compiled(o, d, p.a, p.b, p.k, p.z1, p.z2)
    assert np.array_equal(np.isfinite(fast), np.isfinite(ref))
    assert np.isfinite(ref).sum() > n // 4
    hit = np.isfinite(ref)
    assert np.abs(fast[hit] - ref[hit]).max() < 1e-12


def test_backend_is_chosen_by_the_environment_and_checked(body, monkeypatch):
    rig = Rig.ring(2, (160, 120))
    q = body.neutral()
    monkeypatch.setenv("TRACKER_CONTOURS", "numpy")
    ref = extremal_contours(body, q, rig)
    monkeypatch.setenv("TRACKER_CONTOURS", "numba")
    assert_same_contours(extremal_contours(body, q, rig), ref)
    with pytest.raises(OptionError, match="numba or numpy"):
        extremal_contours(body, q, rig, backend="cuda")


def test_compiled_normal_blocks_equal_the_numpy_reference(body):
    from tracker.contours import cone_normal_blocks

    rng = np.random.default_rng(9)
    rig = random_rig(rng, n=3)
    con = extremal_contours(body, body.random_configuration(rng, 0.4), rig)
    used = np.flatnonzero(con.visible & (rng.random(len(con)) < 0.8))
    grad = rng.normal(0, 1, (len(used), 2))
    weights, r = rng.uniform(0.1, 1.0, len(used)), rng.normal(0, 2, len(used))
    args = (used, grad, con.local_jacobian, con.cone, weights, r, len(body.cones))
    H_ref, b_ref = cone_normal_blocks(*args, backend="numpy")
    H, b = cone_normal_blocks(*args, backend="numba")
    assert np.abs(H_ref).max() > 0
    assert np.abs(H - H_ref).max() <= 1e-10 * np.abs(H_ref).max()
    assert np.abs(b - b_ref).max() <= 1e-10 * np.abs(b_ref).max()
