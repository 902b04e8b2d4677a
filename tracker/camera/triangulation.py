"""Robust triangulation of one person's 2-D keypoints seen by several calibrated cameras.

A learned 2-D detector is wrong in two common ways on multi-camera takes: a view that sees the
person from behind often swaps left and right, and a view may show someone else (a bystander,
or the detector's second choice). So views and labels are chosen by reprojection error, as
Pose2Sim does, before anything is trusted:

1. Hypotheses: every pair of views, every candidate person of each, the second view's labels
   as given or swapped, triangulated.
2. Each other view joins a hypothesis with its candidate and labelling that reproject best, if
   its median reprojection error is within ``max_error`` of the person's image height. The
   hypothesis with the most views (then the lowest error) wins.
3. Per keypoint, the views whose reprojection error exceeds ``max_error`` are dropped, worst
   first, while more than two remain.
4. Left and right of the whole person (the choices above are relative to one view's labels)
   are the ones most views' detector gave; on a tie, the nose decides, which is in front of
   the head: a globally mirrored labelling puts it behind.

Triangulation is the weighted least-squares intersection of the undistorted viewing rays
(weights: the detector's confidences); errors are in pixels of each view.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from tracker.body.keypoint_names import DETECTOR_NAMES, SWAP
from tracker.camera.rig import Rig
from tracker.errors import TrackingError


@dataclass(frozen=True)
class Candidate:
    """One person's 2-D keypoints in one view (DETECTOR_NAMES order).

    Attributes:
        keypoints: (K, 2) pixels.
        confidence: (K,) in [0, 1]; 0 = not detected.
    """

    keypoints: np.ndarray
    confidence: np.ndarray

    def swapped(self) -> Candidate:
        """The same detection with left and right exchanged."""
        return Candidate(self.keypoints[SWAP], self.confidence[SWAP])


@dataclass(frozen=True)
class TriangulatedPerson:
    """The outcome of ``triangulate_person``.

    Attributes:
        points: (K, 3) world metres, NaN where fewer than two views agree.
        views: camera name -> (candidate index, swapped) of the views used.
        errors_px: camera name -> median reprojection error of that view's keypoints, pixels.
        rejected: camera names whose candidates matched no other view.
        used: (K, V) bool, the views (rig order) each keypoint was triangulated from.
    """

    points: np.ndarray
    views: dict[str, tuple[int, bool]]
    errors_px: dict[str, float]
    rejected: tuple[str, ...]
    used: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        """Keypoint name -> (3,) metres (NaN where not triangulated)."""
        return dict(zip(DETECTOR_NAMES, self.points, strict=True))


def intersect_rays(origins: np.ndarray, directions: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted least-squares intersection of rays, per keypoint.

    Args:
        origins: (V, 3) ray origins (camera centres), metres.
        directions: (V, K, 3) unit directions.
        weights: (V, K) >= 0; a keypoint needs two views of positive weight.

    Returns:
        (K, 3) points, NaN where fewer than two views have weight.
    """
    P = np.eye(3) - directions[..., :, None] * directions[..., None, :]  # (V, K, 3, 3)
    A = np.einsum("vk,vkij->kij", weights, P)
    b = np.einsum("vk,vkij,vj->ki", weights, P, origins)
    out = np.full(b.shape, np.nan)
    ok = (weights > 0).sum(0) >= 2
    if ok.any():
        det = np.linalg.det(A[ok])
        good = np.abs(det) > 1e-12
        idx = np.flatnonzero(ok)[good]
        out[idx] = np.linalg.solve(A[idx], b[idx][..., None])[..., 0]
    return out


def aim_point(rig: Rig) -> np.ndarray:
    """(3,) the point nearest every camera's optical axis, metres: where the rig looks."""
    axes = np.stack([cam.R[2] for cam in rig.cameras])[:, None, :]  # (V, 1, 3) unit
    centres = np.stack([cam.center for cam in rig.cameras])
    point = intersect_rays(centres, axes, np.ones((len(rig), 1)))[0]
    return point if np.isfinite(point).all() else centres.mean(0)


class _Views:
    """Per view: rays of every candidate's keypoints (as given and swapped)."""

    def __init__(self, rig: Rig, candidates: Mapping[str, Sequence[Candidate]], min_confidence: float):
        self.rig = rig
        self.names = [n for n in rig.names if candidates.get(n)]
        self.options: dict[str, list[tuple[int, bool, Candidate, np.ndarray, np.ndarray]]] = {}
        for name in self.names:
            cam = rig[name]
            opts = []
            for c, cand in enumerate(candidates[name]):
                for swapped in (False, True):
                    cd = cand.swapped() if swapped else cand
                    w = np.where(cd.confidence >= min_confidence, cd.confidence, 0.0)
                    opts.append((c, swapped, cd, cam.unproject(cd.keypoints), w))
            self.options[name] = opts

    def error(self, name: str, cand: Candidate, w: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(K,) reprojection errors in pixels (inf where not usable)."""
        cam = self.rig[name]
        err = np.full(len(points), np.inf)
        ok = np.isfinite(points).all(1) & (w > 0)
        if ok.any():
            front = cam.in_front(points[ok])
            proj = np.full((ok.sum(), 2), np.nan)
            if front.any():
                proj[front] = cam.project(points[ok][front])
            e = np.linalg.norm(proj - cand.keypoints[ok], axis=1)
            err[ok] = np.where(np.isfinite(e), e, np.inf)
        return err


def _median(errors: np.ndarray, least: int = 4) -> float:
    """Median of the finite errors; inf with fewer than ``least`` of them."""
    finite = errors[np.isfinite(errors)]
    return float(np.median(finite)) if len(finite) >= least else float("inf")


def _scale_px(cand: Candidate, w: np.ndarray) -> float:
    """The person's image height (extent of the confident keypoints), pixels."""
    p = cand.keypoints[w > 0]
    return float(np.ptp(p[:, 1])) if len(p) >= 2 else 0.0


def triangulate_person(
    rig: Rig,
    candidates: Mapping[str, Sequence[Candidate]],
    *,
    max_error: float = 0.06,
    min_confidence: float = 0.3,
    up: np.ndarray = (0.0, 0.0, 1.0),
    near: np.ndarray | None = None,
) -> TriangulatedPerson:
    """The subject, triangulated robustly (see the module docstring): of the people seen by
    three views or more (by two when no one is), the one nearest the point the cameras aim
    at (``aim_point``): bystanders stand around the capture volume, the subject in it.

    Args:
        rig: the cameras.
        candidates: camera name -> the people detected in that view (may be empty).
        max_error: a view agrees when its median reprojection error is below this fraction
            of the person's image height in that view (and a keypoint is kept from a view
            when its own error is below it).
        min_confidence: keypoints below this confidence are not used.
        up: the world's up direction (Z-up by convention).
        near: (3,) metres: pick the person nearest this point instead of the aim point (the
            subject's pelvis in the previous frame, to follow one person through a take).

    Raises:
        TrackingError: when fewer than two views agree on one person, naming the views.
    """
    views = _Views(rig, candidates, min_confidence)
    K = len(DETECTOR_NAMES)
    origins = {n: rig[n].center for n in views.names}
    aim = aim_point(rig) if near is None else np.asarray(near, float)
    enough = min(3, len(views.names))  # this many views agreeing is a person, not a coincidence
    hypotheses = []  # (capped views, distance to the aim point, hip, views, mean error, assignment)
    for a, b in combinations(views.names, 2):
        for ca, sa, cand_a, rays_a, wa in views.options[a]:
            if sa:  # the first view fixes the labelling; the mirror is resolved at the end
                continue
            for cb, sb, cand_b, rays_b, wb in views.options[b]:
                X = intersect_rays(
                    np.stack([origins[a], origins[b]]), np.stack([rays_a, rays_b]), np.stack([wa, wb])
                )
                ea = _median(views.error(a, cand_a, wa, X))
                eb = _median(views.error(b, cand_b, wb, X))
                if ea > max_error * max(_scale_px(cand_a, wa), 1.0) or eb > max_error * max(
                    _scale_px(cand_b, wb), 1.0
                ):
                    continue
                assign, total = {a: (ca, False, ea), b: (cb, sb, eb)}, ea + eb
                for name in views.names:
                    if name in (a, b):
                        continue
                    scored = []
                    for c, s, cand, _, w in views.options[name]:
                        e = _median(views.error(name, cand, w, X))
                        if np.isfinite(e):
                            scored.append((e, c, s, cand, w))
                    if not scored:
                        continue
                    e, c, s, cand, w = min(scored, key=lambda t: t[0])
                    if e <= max_error * max(_scale_px(cand, w), 1.0):
                        assign[name] = (c, s, e)
                        total += e
                # the subject: seen by the most views, then nearest the point the cameras aim at
                hip = X[[DETECTOR_NAMES.index("RHip"), DETECTOR_NAMES.index("LHip")]].mean(0)
                off = float(np.linalg.norm(hip - aim)) if np.isfinite(hip).all() else np.inf
                hypotheses.append(
                    (min(len(assign), enough), off, hip, len(assign), total / len(assign), assign)
                )
    best = _choose(hypotheses, follow=near is not None)
    if best is None or len(best[1]) < 2:
        seen = ", ".join(repr(n) for n in views.names) or "none"
        raise TrackingError(
            f"no two views agree on one person (views with a detection: {seen}; "
            f"cameras without one: {', '.join(repr(n) for n in rig.names if n not in views.names) or 'none'}): "
            "give the first pose with --init (a TRC) or --init-q (a q.csv)"
        )
    assign = best[1]
    used_names = [n for n in rig.names if n in assign]
    chosen = {n: views.options[n][2 * assign[n][0] + int(assign[n][1])] for n in used_names}
    # per-keypoint outlier rejection, worst view first
    V = len(used_names)
    W = np.stack([chosen[n][4] for n in used_names])
    rays = np.stack([chosen[n][3] for n in used_names])
    C = np.stack([origins[n] for n in used_names])
    limits = np.array([max_error * max(_scale_px(chosen[n][2], chosen[n][4]), 1.0) for n in used_names])
    for _ in range(V):
        X = intersect_rays(C, rays, W)
        E = np.stack([views.error(n, chosen[n][2], W[v], X) for v, n in enumerate(used_names)])  # (V, K)
        ratio = np.where(W > 0, E / limits[:, None], 0.0)
        worst = np.argmax(ratio, axis=0)
        bad = (ratio[worst, np.arange(K)] > 1.0) & ((W > 0).sum(0) > 2)
        if not bad.any():
            break
        W[worst[bad], np.flatnonzero(bad)] = 0.0
    X = intersect_rays(C, rays, W)
    E = np.stack([views.error(n, chosen[n][2], W[v], X) for v, n in enumerate(used_names)])
    # left/right of the whole person: the nose is in front of the head
    # the labelling most views' detector gave (a view from behind swaps, but seldom most of
    # them); on a tie, the nose, which is in front of the head
    votes = sum(-1 if assign[n][1] else 1 for n in used_names)
    flip = votes < 0 or (votes == 0 and _mirrored(X, np.asarray(up, float)))
    if flip:
        X = X[SWAP]
        W = W[:, SWAP]
        E = E[:, SWAP]
    used = np.zeros((K, len(rig)), bool)
    for v, n in enumerate(used_names):
        used[:, rig.names.index(n)] = W[v] > 0
    errors = {}
    for v, n in enumerate(used_names):
        finite = E[v][np.isfinite(E[v])]
        errors[n] = float(np.median(finite)) if len(finite) else float("inf")
    views_out = {n: (assign[n][0], bool(assign[n][1]) != flip) for n in used_names}
    rejected = tuple(n for n in views.names if n not in assign)
    return TriangulatedPerson(X, views_out, errors, rejected, used)


def _choose(hypotheses: list, same_person: float = 0.3, follow: bool = False, radius: float = 0.5):
    """The subject's best hypothesis: of those with the most views (capped at ``enough``), the
    person nearest the aim point; then, among that person's hypotheses (hips within
    ``same_person`` metres), the one with the most views and the lowest mean error. With
    ``follow`` (the point is the previous frame's pelvis), a person within ``radius`` metres of
    it comes first, however few views agree on them: one person is followed through the take."""
    if not hypotheses:
        return None
    if follow and any(h[1] < radius for h in hypotheses):
        hypotheses = [h for h in hypotheses if h[1] < radius]
    top = max(h[0] for h in hypotheses)
    nearest = min((h for h in hypotheses if h[0] == top), key=lambda h: h[1])
    if not np.isfinite(nearest[2]).all():
        same = [nearest]
    else:
        same = [
            h
            for h in hypotheses
            if np.isfinite(h[2]).all() and np.linalg.norm(h[2] - nearest[2]) < same_person
        ]
    chosen = max(same, key=lambda h: (h[3], -h[4]))
    return None, chosen[5]


def _mirrored(X: np.ndarray, up: np.ndarray) -> bool:
    """True when the labels are mirrored: the nose lies behind the head for L/R as labelled."""
    idx = {n: i for i, n in enumerate(DETECTOR_NAMES)}
    lr = []
    for r, l in (("RShoulder", "LShoulder"), ("RHip", "LHip")):
        if np.isfinite(X[idx[r]]).all() and np.isfinite(X[idx[l]]).all():
            lr.append(X[idx[l]] - X[idx[r]])
    nose, head = X[idx["Nose"]], X[idx["Head"]]
    if not lr or not (np.isfinite(nose).all() and np.isfinite(head).all()):
        return False
    forward = np.cross(np.mean(lr, axis=0), up)  # x = y cross z: left cross up points forward
    return float(np.dot(nose - head, forward)) < 0.0
