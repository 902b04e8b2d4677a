"""The 2-D keypoint term: Jacobian and gradient against finite differences, labels, robustness."""

import numpy as np
import pinocchio as pin
from conftest import random_rig

from tracker.body.keypoint_names import DETECTOR_NAMES, SWAP
from tracker.body.numdiff import fd_jacobian
from tracker.evidence.keypoints2d import Keypoints2D
from tracker.fit.keypoint_term import KeypointTerm


def _detections(body, rig, q, rng, noise=2.0):
    """Per camera, the body keypoints at q projected, with noise, in DETECTOR_NAMES order."""
    X = body.keypoints(q)
    out = []
    for cam in rig.cameras:
        pix = np.full((len(DETECTOR_NAMES), 2), np.nan)
        conf = np.zeros(len(DETECTOR_NAMES))
        for d, name in enumerate(DETECTOR_NAMES):
            if name in body.keypoint_names:
                pix[d] = cam.project(X[body.keypoint_names.index(name)][None])[0] + rng.normal(0, noise, 2)
                conf[d] = rng.uniform(0.5, 1.0)
        out.append(Keypoints2D(pix, conf))
    return out


class _View:
    def __init__(self, kp):
        self.keypoints = kp


def test_keypoint_jacobian_matches_finite_differences_through_integrate(body):
    rng = np.random.default_rng(3)
    rig = random_rig(rng, n=3, distortion=True)
    q_true = body.random_configuration(rng, 0.3)
    views = [(j, kp) for j, kp in enumerate(_detections(body, rig, q_true, rng, noise=5.0))]
    term = KeypointTerm(body, rig, weight=3.0, scale=10.0)
    q = pin.integrate(body.model, q_true, rng.normal(0, 0.02, body.nv))
    state = term.evaluate(q, views)
    fd = fd_jacobian(body.model, lambda qq: term.evaluate(qq, views, jacobians=False).residuals, q)
    # central differences with eps 1e-6 on a smooth projection: truncation ~1e-9 px per unit,
    # round-off ~1e-10 / 1e-6; 1e-6 relative is three orders above both
    assert state.residuals.shape[0] > 20
    np.testing.assert_allclose(state.jacobians, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())
    # the gradient of the Cauchy cost is J^T (IRLS weights) e
    _, g = KeypointTerm.normal_equations(state)
    g_fd = fd_jacobian(body.model, lambda qq: np.array(term.evaluate(qq, views, jacobians=False).cost), q)
    np.testing.assert_allclose(g, g_fd, rtol=1e-5, atol=1e-6 * np.abs(g_fd).max())


def test_swapped_view_is_relabelled_at_the_start_pose(body):
    rng = np.random.default_rng(5)
    rig = random_rig(rng, n=3, distortion=False)
    q = body.random_configuration(rng, 0.2)
    dets = _detections(body, rig, q, rng, noise=1.0)
    dets[1] = dets[1].swapped()  # a view from behind, left and right exchanged
    term = KeypointTerm(body, rig)
    chosen = term.choose_labels(q, [_View(k) for k in dets])
    assert [j for j, _ in chosen] == [0, 1, 2]
    np.testing.assert_array_equal(chosen[1][1].pixels, dets[1].pixels[SWAP])
    np.testing.assert_array_equal(chosen[0][1].pixels, dets[0].pixels)


def test_a_wrong_detection_pulls_less_than_a_right_one(body):
    """Cauchy loss: the influence |d cost / d e| of a keypoint 20 scales off is below a tenth of
    one at 1 scale."""
    rng = np.random.default_rng(8)
    rig = random_rig(rng, n=1, distortion=False)
    q = body.random_configuration(rng, 0.1)
    term = KeypointTerm(body, rig, weight=1.0, scale=10.0, hip_weight=1.0)
    influences = []
    for offset in (10.0, 200.0):
        det = _detections(body, rig, q, rng, noise=0.0)[0]
        pix = det.pixels.copy()
        pix[DETECTOR_NAMES.index("RWrist"), 0] += offset
        state = term.evaluate(q, [(0, Keypoints2D(pix, np.where(det.confidence > 0, 1.0, 0.0)))])
        k = int(np.argmax(np.abs(state.residuals[:, 0])))
        influences.append(state.weights[k] * abs(state.residuals[k, 0]))
    assert influences[1] < 0.1 * influences[0]
