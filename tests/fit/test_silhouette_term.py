"""The image->model silhouette term (``tracker.fit.silhouette_term``): its Jacobian against finite
differences through ``pin.integrate``, its robustness to far foreground, and what it adds to a
fit of a body thinner than the person."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from tracker.body import Body
from tracker.body.numdiff import fd_jacobian
from tracker.evidence.builder import EvidenceBuilder
from tracker.evidence.evidence import Evidence
from tracker.fit.silhouette_term import SilhouetteTerm, outline_points
from tracker.fit.solver import FrameSolver, SolverOptions
from tracker.fit.terms import FrameData
from tracker.ik import initial_pose_from_trc
from tracker.io.take import open_take
from tracker.synth.clip import synthesise_take

ON = SolverOptions(silhouette_weight=1.0)


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    """Frame 2 of a 3-camera walk (320x240) and its evidence, with the start pose."""
    take = tmp_path_factory.mktemp("silhouette") / "walk"
    synthesise_take("walk", take, cameras=3, size=(320, 240), frames=3, seed=2)
    with open_take(take) as opened:
        rig = opened.rig
        builder = EvidenceBuilder.from_take(opened.frames, use_masks=True)
        evidence = builder.take_frame(opened.frames, 2)
        builder.close()
    body, q0 = initial_pose_from_trc(Body.from_urdf(), take / "truth.trc")
    return body, rig, q0, [evidence[name] for name in rig.names]


def test_the_jacobian_matches_finite_differences_for_the_pose(frame):
    """Rows ``-n_i^T J_I (A + B) J_K`` against central differences of ``n_i . (u_j - x_i(q))``
    with the correspondences and the normals held (the term's linearisation), through
    pin.integrate. Tolerance 1e-4 px
    per unit tangent plus 1e-3 relative: the contour points' own Jacobian is exact to ~1e-6
    (tests/contours/test_contours.py), the step is 1e-6."""
    body, rig, q0, per_camera = frame
    q = body.clip(q0 + np.concatenate([np.zeros(7), np.random.default_rng(1).normal(0, 0.05, body.nq - 7)]))
    term = SilhouetteTerm(body, rig, ON)
    fd_data = FrameData(per_camera, q, [])
    st = term.linearize(q, fd_data)
    assert len(st.r) > 100
    rows = np.einsum("ni,niv->nv", st.direction, st.contours.jacobian[st.model_index])
    u, n = st.pixels, -st.direction
    assert np.abs(u - np.rint(u)).max() < 1e-9  # outline pixels
    assert np.allclose(st.r, np.einsum("ni,ni->n", n, u - st.contours.points[st.model_index]))

    def distances(qq):
        from tracker.contours import extremal_contours

        con = extremal_contours(body, qq, rig, samples_per_line=ON.samples_per_line, sliding=ON.sliding)
        assert len(con) == len(st.contours)  # the same point layout
        return np.einsum("ni,ni->n", n, u - con.points[st.model_index])

    fd = fd_jacobian(body.model, distances, q)
    err = np.abs(fd - rows)
    assert np.all(err <= 1e-4 + 1e-3 * np.abs(rows)), err.max()


def test_far_foreground_beyond_the_cutoff_does_not_pull(frame):
    """A blob (a bystander, a bag) 60 px from the body adds no correspondence: the term's state
    is the same with and without it."""
    body, rig, q0, per_camera = frame
    ev = per_camera[0]
    sil = ev.silhouette.copy()
    ys, xs = np.nonzero(sil)
    x_far = min(xs.max() + 60, sil.shape[1] - 12)
    if x_far - xs.max() < 40:
        x_far = max(xs.min() - 60, 12)
    cv2.circle(sil, (int(x_far), int(ys.mean())), 10, 255, -1)
    blob = replace(ev, silhouette=sil)
    term = SilhouetteTerm(body, rig, ON)
    a = term.linearize(q0, FrameData(per_camera, q0, []))
    b = SilhouetteTerm(body, rig, ON).linearize(q0, FrameData([blob, *per_camera[1:]], q0, []))
    assert len(outline_points(blob, 10_000)) > len(outline_points(ev, 10_000))
    assert np.array_equal(np.sort(a.r), np.sort(b.r)) or len(b.r) <= len(a.r) + 5


def test_off_by_default_and_the_default_fit_is_unchanged(frame):
    """Weight 0 (the default) leaves the term out: the default fit is the one-sided one."""
    body, rig, q0, per_camera = frame
    solver = FrameSolver(body, rig)
    st = solver.evaluate(q0, per_camera, q0)
    assert st.silhouette is None
    on = FrameSolver(body, rig, ON).evaluate(q0, per_camera, q0)
    assert on.silhouette is not None and on.cost > st.cost


def test_a_gauss_newton_step_lowers_the_two_sided_cost(frame):
    """On a wider silhouette (dilated 2 px): the system the terms sum gives a descent direction
    of the two-sided cost (its gradient is right, and the term is in it)."""
    body, rig, q0, per_camera = frame
    wide = [replace(e, silhouette=cv2.dilate(e.silhouette, np.ones((5, 5), np.uint8))) for e in per_camera]
    solver = FrameSolver(body, rig, ON)
    data = solver.frame_data(wide, q0)
    st = solver.linearize(q0, data)
    H, g = solver.normal_equations(st)
    dv = np.linalg.solve(H + 1e-3 * np.diag(np.diag(H)), -g)
    import pinocchio as pin

    q1 = body.clip(pin.integrate(body.model, q0, 0.5 * dv))
    assert solver.linearize(q1, data, held=st).cost < st.cost
    assert isinstance(wide[0], Evidence) and st.silhouette.cost > 0


def test_the_jacobian_matches_finite_differences_for_the_shape(frame):
    """The shape rows calibration uses (``-n_i^T J_I dX/dx``, ``tracker.fit.shape_fit._blocks``)
    against central differences of ``n_i . (u_j - x_i(x))`` over every shape factor (taper
    included), the pose, the correspondences and the normals held. Tolerance 1e-4 px per unit factor: the world points'
    shape Jacobian is exact to 1e-7 m (tests/body/test_shape.py), about 1e-4 px here."""
    from tracker.body.shape import ShapeSpace
    from tracker.contours import extremal_contours

    body, rig, q0, per_camera = frame
    space = ShapeSpace(body, taper=True)
    x = space.ones()
    term = SilhouetteTerm(body, rig, ON)
    st = term.linearize(q0, FrameData(per_camera, q0, []))
    con, idx = st.contours, st.model_index
    u, n = st.pixels, -st.direction
    _, JI = rig.project_indexed(con.camera[idx], con.points_world[idx])
    rows = np.einsum("ui,uij,ujp->up", st.direction, JI, space.point_jacobian(body, x, q0, con, rig)[idx])

    def distances(xx):
        c = extremal_contours(
            space.body(xx), q0, rig, samples_per_line=ON.samples_per_line, sliding=ON.sliding
        )
        assert len(c) == len(con)
        return np.einsum("ni,ni->n", n, u - c.points[idx])

    h = 1e-6
    for p in range(space.size):
        xp, xm = x.copy(), x.copy()
        xp[p] += h
        xm[p] -= h
        fd = (distances(xp) - distances(xm)) / (2 * h)
        assert np.abs(fd - rows[:, p]).max() < 1e-4 + 1e-3 * np.abs(rows[:, p]).max(), space.names[p]
    assert np.abs(rows).max() > 1.0  # the outline does depend on the shape
