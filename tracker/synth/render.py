"""Rendering of the body's cones per camera: part labels, depth and a shaded image.

Every pixel's viewing ray is cast exactly against the cones (``tracker.synth.raycast``: its broad
phase casts only the pixels of each cone's image rectangle, so the cost follows the body's image
area, not the image size).

Shading is Lambertian with the exact surface normal at the hit (``tracker.synth.raycast``) times a
per-part colour (clothes, ``PosedCones.colours``), so an arm in front of the torso shows as an
edge."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from tracker.body.body import Body
from tracker.camera.camera import Camera
from tracker.synth.raycast import Hits, PosedCones, cast, cast_grid

#: Default key light: direction *towards* the light, world frame (up, in front, a little left).
LIGHT = (0.45, 0.3, 1.0)
#: Shading weights: ambient + key * max(0, n . light) + sky * (1 + n_z) / 2.
AMBIENT, KEY, SKY = 0.18, 0.62, 0.28


class Render(NamedTuple):
    """One camera's rendering of the body.

    Attributes:
        labels: (H, W) int16, index in ``body.cones`` of the part the pixel-centre ray meets
            first, -1 for background.
        depth: (H, W) float32, metres along the (unit) viewing ray to the first hit, inf for
            background.
        image: (H, W, 3) float32 RGB in [0, 1] of the shaded body (0 on background;
            averaged over the sub-samples when supersampling).
        coverage: (H, W) float32 in [0, 1], fraction of the pixel's sub-samples on the body
            (equal to ``labels >= 0`` without supersampling).
    """

    labels: np.ndarray
    depth: np.ndarray
    image: np.ndarray
    coverage: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        """(H, W) bool silhouette: ``labels >= 0``."""
        return self.labels >= 0


def shade(normals_world: np.ndarray, albedo: np.ndarray, light: np.ndarray = LIGHT) -> np.ndarray:
    """Lambertian radiance: ``albedo (AMBIENT + KEY max(0, n . l) + SKY (1 + n_z) / 2)``.

    Args:
        normals_world: (N, 3) unit outward normals, world frame.
        albedo: (N, 3) RGB albedo.
        light: (3,) direction towards the key light, world (any length).

    Returns:
        (N, 3) RGB, clipped to [0, 1].
    """
    ell = np.asarray(light, float)
    ell = ell / np.linalg.norm(ell)
    lam = AMBIENT + KEY * np.maximum(normals_world @ ell, 0.0) + SKY * 0.5 * (1.0 + normals_world[:, 2])
    return np.clip(albedo * lam[:, None], 0.0, 1.0)


def render(
    body: Body,
    q: np.ndarray,
    camera: Camera,
    *,
    supersample: int = 1,
    light=LIGHT,
    colours: np.ndarray | None = None,
    cones: PosedCones | None = None,
) -> Render:
    """Ray-cast the body at q into one camera.

    Args:
        body: the body model.
        q: (nq,) configuration.
        camera: the camera (distortion included).
        supersample: s; the shaded image and ``coverage`` average s x s rays per pixel
            (anti-aliasing); labels and depth always come from the pixel-centre rays.
        light: (3,) direction towards the key light, world frame.
        colours: (C, 3) RGB albedo in [0, 1] per cone (default :func:`part_colours`).
        cones: ``PosedCones.of(body, q, colours)`` computed once for several cameras (then
            ``q`` and ``colours`` are not used).

    Returns:
        the Render (labels, depth, shaded image, coverage).
    """
    posed = PosedCones.of(body, q, colours) if cones is None else cones
    return render_cones(posed, camera, supersample=supersample, light=light)


def render_cones(cones: PosedCones, camera: Camera, *, supersample: int = 1, light=LIGHT) -> Render:
    """Ray-cast posed cones into one camera (see :func:`render`; labels index ``cones``)."""
    s = int(supersample)
    if s < 1:
        raise ValueError(f"supersample must be a positive integer, got {supersample!r}")
    ray, cone, depth_hit, normals, (h, w) = cast_grid(cones, camera, 1)
    labels = np.full(h * w, -1, np.int16)
    labels[ray] = cone
    depth = np.full(h * w, np.inf, np.float32)
    depth[ray] = depth_hit
    if s == 1:
        image = np.zeros((h * w, 3), np.float32)
        image[ray] = shade(normals, cones.colours[cone], light)
        coverage = (labels >= 0).astype(np.float32)
    else:
        ray, cone, _, normals, (hs, ws) = cast_grid(cones, camera, s)
        rgb = shade(normals, cones.colours[cone], light)
        parent = (ray // ws // s) * w + (ray % ws) // s  # the image pixel of each sub-sample
        weight = 1.0 / (s * s)
        coverage = (np.bincount(parent, minlength=h * w) * weight).astype(np.float32)
        image = np.stack(
            [np.bincount(parent, weights=rgb[:, i], minlength=h * w) * weight for i in range(3)], axis=1
        ).astype(np.float32)
    return Render(labels.reshape(h, w), depth.reshape(h, w), image.reshape(h, w, 3), coverage.reshape(h, w))


def render_pixels(body: Body, q: np.ndarray, camera: Camera, pixels: np.ndarray) -> Hits:
    """Part labels and depths at arbitrary (sub-pixel) image points, by exact ray casting.

    Args:
        body: the body model.
        q: (nq,) configuration.
        camera: the camera.
        pixels: (N, 2) pixel coordinates ``(u, v)``, (0, 0) the centre of the top-left pixel.

    Returns:
        Hits for the rays through those points (depth in metres along the unit ray).
    """
    pixels = np.asarray(pixels, float).reshape(-1, 2)
    return cast(PosedCones.of(body, q), camera.center, camera.unproject(pixels))
