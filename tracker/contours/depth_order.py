"""Depth maps of a body's predicted image, for the depth order between several people.

A truncated cone is convex, so its image is the convex hull of its two projected end ellipses
(as ``tracker.contours.silhouette`` draws it). Each cone's hull is painted with the cone's depth
(the mean camera-frame z of its end-ellipse points, metres), far cones first, so every pixel
holds the depth of the nearest cone covering it. Between two people that is a z-buffer at the
resolution of one cone's depth: coarse inside one body, enough to tell which of two bodies a
pixel belongs to where they overlap.
"""

from __future__ import annotations

import cv2
import numpy as np

from tracker.body.body import Body
from tracker.camera.camera import MIN_DEPTH, Camera
from tracker.contours.silhouette import end_rings

#: Fractional bits of the hulls' vertices (1/16 pixel).
_SHIFT = 4


def body_depth(body: Body, q: np.ndarray, camera: Camera, ellipse_points: int = 12) -> np.ndarray:
    """The body's depth image at q in one camera.

    Args:
        body: the body.
        q: (nq,) configuration.
        camera: the camera.
        ellipse_points: points per projected end ellipse.

    Returns:
        (height, width) float32: per pixel the camera-frame depth of the nearest cone whose
        image covers it, metres; inf where no cone does. A cone reaching behind the camera
        (any point closer than ``MIN_DEPTH``) is not drawn.
    """
    rings = end_rings(body, ellipse_points)  # (C, 2n, 3) cone frames
    R, t = body.cone_poses(np.asarray(q, float))
    world = np.einsum("cij,cnj->cni", R, rings) + t[:, None, :]
    cam = camera.to_camera(world)  # (C, 2n, 3)
    depth = cam[..., 2].mean(axis=1)
    front = np.all(cam[..., 2] > MIN_DEPTH, axis=1)
    pixels = camera.project_camera(cam)
    out = np.full((camera.height, camera.width), np.inf, np.float32)
    scale = float(1 << _SHIFT)
    for c in np.argsort(-depth):  # far first: the nearer cones paint over them
        if not front[c] or not np.all(np.isfinite(pixels[c])):
            continue
        hull = cv2.convexHull(np.round(pixels[c] * scale).astype(np.int32))
        cv2.fillConvexPoly(out, hull, float(depth[c]), lineType=cv2.LINE_8, shift=_SHIFT)
    return out


def nearer_others(depths: list[np.ndarray], person: int, grow_px: int = 3) -> np.ndarray:
    """(H, W) bool: pixels where another body of ``depths`` lies in front of ``person``'s.

    ``person``'s depth is carried ``grow_px`` pixels beyond its outline (a minimum filter), so
    that its own outline pixels compare with its own depth, not with infinity; the result is
    grown by ``grow_px`` (the predictions' error). Where ``person`` has no depth at all, any
    other body counts as in front.

    Args:
        depths: per person the (H, W) float32 ``body_depth`` of one camera (inf: no body).
        person: index into ``depths``.
        grow_px: pixels, >= 0.
    """
    others = [d for i, d in enumerate(depths) if i != person]
    if not others:
        return np.zeros(depths[person].shape, bool)
    nearest = np.minimum.reduce(others) if len(others) > 1 else others[0]
    own = depths[person]
    if grow_px > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow_px + 1, 2 * grow_px + 1))
        own = cv2.erode(own, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=np.inf)
    front = (nearest < own).astype(np.uint8)
    if grow_px > 0:
        front = cv2.dilate(front, kernel)
    return front.astype(bool)
