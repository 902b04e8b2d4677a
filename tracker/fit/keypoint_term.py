"""The 2-D keypoint term of the per-frame cost: detected keypoints against the model's, projected.

For camera j and body keypoint k seen by the detector at pixel ``u_jk`` with confidence
``c_jk``, the residual is the 2-vector ``e_jk(q) = proj_j(X_k(q)) - u_jk`` (pixels) and the cost

    E_kp(q) = weight * sum_jk c_jk * s^2 * log(1 + |e_jk|^2 / s^2) / 2,

a Cauchy loss of scale ``s`` pixels: quadratic (``c |e|^2 / 2``) for small errors, growing only
logarithmically beyond ``s``, so a wrong detection (the other leg, a bystander's hand) barely
pulls. Its Gauss-Newton linearisation uses the IRLS weight ``c / (1 + |e|^2 / s^2)`` and the
Jacobian ``d proj / dX (X_k) @ J_k(q)``, ``J_k`` the keypoint's (3, nv) LOCAL_WORLD_ALIGNED
Pinocchio Jacobian (the keypoint is its frame's origin, so its linear rows are the point's
velocity).

A view from behind often swaps the detector's left and right: each view's labelling (as given,
or swapped) is chosen once per frame, the one with the lower cost at the frame's start pose.

The detector's "Hip" is not one of its keypoints, and MediaPipe's hips lie on the skin, lateral
and above the joint centres: hips get ``hip_weight`` (dimensionless, relative).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracker.body.body import Body
from tracker.body.keypoint_names import DETECTOR_NAMES
from tracker.camera.rig import Rig
from tracker.evidence.keypoints2d import Keypoints2D
from tracker.fit.terms import CostTerm, FrameData


@dataclass(frozen=True)
class KeypointState:
    """The keypoint term at one configuration.

    Attributes:
        cost: the term's cost (pixels^2, weighted).
        residuals: (N, 2) pixels, the used (camera, keypoint) pairs.
        jacobians: (N, 2, nv) d residual / d v.
        weights: (N,) IRLS weights (weight * confidence / (1 + |e|^2 / s^2)).
    """

    cost: float
    residuals: np.ndarray
    jacobians: np.ndarray
    weights: np.ndarray


class KeypointTerm(CostTerm):
    """The keypoint term for a body and a rig.

    Args:
        body: the body.
        rig: the cameras (at the processing resolution).
        weight: relative weight against the chamfer term (dimensionless: one keypoint counts
            like ``weight`` contour points at the same pixel error).
        scale: Cauchy scale s, pixels.
        min_confidence: detections below this confidence are ignored.
        hip_weight: relative weight of RHip / LHip (MediaPipe's hips are not joint centres).
    """

    def __init__(
        self,
        body: Body,
        rig: Rig,
        weight: float = 20.0,
        scale: float = 10.0,
        min_confidence: float = 0.3,
        hip_weight: float = 0.5,
    ):
        self.body, self.rig = body, rig
        self.weight, self.scale, self.min_confidence = float(weight), float(scale), float(min_confidence)
        pairs = [
            (d, body.keypoint_names.index(n))
            for d, n in enumerate(DETECTOR_NAMES)
            if n in body.keypoint_names
        ]
        self.detector_index = np.array([d for d, _ in pairs], int)
        self.body_index = np.array([b for _, b in pairs], int)
        names = [DETECTOR_NAMES[d] for d in self.detector_index]
        self.relative = np.array([hip_weight if n in ("RHip", "LHip") else 1.0 for n in names])

    def _views(self, per_camera: list) -> list[tuple[int, Keypoints2D]]:
        out = []
        for j, ev in enumerate(per_camera):
            kp = getattr(ev, "keypoints", None) if ev is not None else None
            if kp is not None:
                out.append((j, kp))
        return out

    def choose_labels(self, q: np.ndarray, per_camera: list) -> list[tuple[int, Keypoints2D]]:
        """Per view with keypoints, its labelling (as given or swapped) of lower cost at q."""
        views = self._views(per_camera)
        if not views:
            return []
        X = self.body.landmarks(q)[self.body_index]
        chosen = []
        for j, kp in views:
            best = None
            for cand in (kp, kp.swapped()):
                cost = self._cost_of(j, cand, X)
                if best is None or cost < best[0]:
                    best = (cost, cand)
            chosen.append((j, best[1]))
        return chosen

    def _cost_of(self, j: int, kp: Keypoints2D, X: np.ndarray) -> float:
        cam = self.rig[j]
        c = np.where(
            kp.confidence[self.detector_index] >= self.min_confidence, kp.confidence[self.detector_index], 0
        )
        front = cam.in_front(X)
        ok = (c > 0) & front & np.isfinite(kp.pixels[self.detector_index]).all(1)
        if not ok.any():
            return 0.0
        e = cam.project(X[ok]) - kp.pixels[self.detector_index][ok]
        s2 = self.scale**2
        return float(
            self.weight * np.sum(c[ok] * self.relative[ok] * 0.5 * s2 * np.log1p((e * e).sum(1) / s2))
        )

    def evaluate(
        self, q: np.ndarray, views: list[tuple[int, Keypoints2D]], jacobians: bool = True
    ) -> KeypointState:
        """Cost, residuals, Jacobians and IRLS weights at q for the labelled ``views``
        (``choose_labels``)."""
        nv = self.body.nv
        if not views:
            return KeypointState(0.0, np.zeros((0, 2)), np.zeros((0, 2, nv)), np.zeros(0))
        X = self.body.landmarks(q)[self.body_index]
        Jk = self.body.landmark_jacobians(q)[self.body_index] if jacobians else None
        s2 = self.scale**2
        res, jac, wts, cost = [], [], [], 0.0
        for j, kp in views:
            cam = self.rig[j]
            conf = kp.confidence[self.detector_index]
            pix = kp.pixels[self.detector_index]
            ok = (conf >= self.min_confidence) & cam.in_front(X) & np.isfinite(pix).all(1)
            if not ok.any():
                continue
            proj, Jp = cam.project_with_jacobian(X[ok])  # (n, 2), (n, 2, 3)
            e = proj - pix[ok]
            c = self.weight * conf[ok] * self.relative[ok]
            d2 = (e * e).sum(1) / s2
            cost += float(np.sum(c * 0.5 * s2 * np.log1p(d2)))
            res.append(e)
            wts.append(c / (1.0 + d2))
            if jacobians:
                jac.append(np.einsum("nij,njv->niv", Jp, Jk[ok]))
        if not res:
            return KeypointState(0.0, np.zeros((0, 2)), np.zeros((0, 2, nv)), np.zeros(0))
        J = np.concatenate(jac) if jacobians else np.zeros((0, 2, nv))
        return KeypointState(cost, np.concatenate(res), J, np.concatenate(wts))

    def linearize(
        self, q: np.ndarray, frame: FrameData, held: KeypointState | None = None, shared: dict | None = None
    ) -> KeypointState:
        """The term at q for the frame's labelled views (the ``CostTerm`` contract)."""
        return self.evaluate(q, frame.keypoints)

    def add_normal_equations(self, state: KeypointState, H: np.ndarray, g: np.ndarray) -> None:
        if len(state.weights):
            Hk, gk = self.normal_equations(state)
            H += Hk
            g += gk

    @staticmethod
    def normal_equations(state: KeypointState) -> tuple[np.ndarray, np.ndarray]:
        """(nv, nv) Gauss-Newton matrix and (nv,) gradient of the term (IRLS weights)."""
        J, e, w = state.jacobians, state.residuals, state.weights
        H = np.einsum("n,niv,niu->vu", w, J, J)
        g = np.einsum("n,niv,ni->v", w, J, e)
        return H, g
