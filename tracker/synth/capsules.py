"""A second renderer, not made of the tracker's cones: round cones (capsules with two radii).

Each body part becomes the convex hull of two spheres on its cone's axis, at z1 and z2, of
radius ``sqrt(a b) (1 + k z)``: circular cross-sections where the cones are elliptical, and
rounded ends where they are cut flat. A take rendered with it tests calibration and tracking
without the inverse crime (the model cannot match the images exactly).

The silhouette of a sphere of radius r at depth d is drawn as a disc of radius ``f r / d``
(pixels; exact on the optical axis, a few per cent too narrow at the corners of a 60 degree
field of view), and a part's silhouette is the convex hull of its two discs. With lens
distortion the discs' centres are distorted and their radii are not (a sub-pixel error for the
``tracker.synth.rigs`` cameras' k1 >= -0.25 on these sizes).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from tracker.body.body import Body
from tracker.camera.camera import Camera
from tracker.camera.rig import Rig
from tracker.synth.scene import SynthOptions
from tracker.synth.writer import write_synthetic_take

_SHIFT = 4  # sub-pixel bits of cv2.fillConvexPoly


def capsule_mask(body: Body, q: np.ndarray, camera: Camera, points: int = 24) -> np.ndarray:
    """(H, W) uint8 {0, 255} silhouette of the round-cone body at q seen by ``camera``."""
    R, t = body.cone_poses(q)
    P = body.cone_params
    w, h = camera.size
    mask = np.zeros((h, w), np.uint8)
    ring = np.stack([np.cos(np.linspace(0, 2 * np.pi, points, endpoint=False)),
                     np.sin(np.linspace(0, 2 * np.pi, points, endpoint=False))], 1)  # fmt: skip
    f = float(camera.K[0, 0])
    for i in range(len(body.cones)):
        ends = np.stack([t[i] + R[i][:, 2] * z for z in (P.z1[i], P.z2[i])])
        radii = np.sqrt(P.a[i] * P.b[i]) * (1 + P.k[i] * np.array([P.z1[i], P.z2[i]]))
        depth = ends @ camera.R[2] + camera.t[2]
        if np.any(depth < 0.05):
            continue
        centres = camera.project(ends)
        pix = np.concatenate([c + ring * (f * r / d) for c, r, d in zip(centres, radii, depth, strict=True)])
        hull = cv2.convexHull(np.rint(pix * (1 << _SHIFT)).astype(np.int32))
        cv2.fillConvexPoly(mask, hull, 255, lineType=cv2.LINE_8, shift=_SHIFT)
    return mask


def write_capsule_take(
    out: Path, body: Body, qs: np.ndarray, rig: Rig, *, rate: float, seed: int = 0, masks: bool = True
) -> None:
    """A take folder like ``write_synthetic_take``'s whose images and masks show the
    round-cone body (flat grey, shaded by a vertical ramp, on the scene's empty background).
    Without ``masks`` there is no masks/ folder: a run subtracts the empty-scene frame."""
    out = Path(out)
    opts = SynthOptions(noise_sigma=2.0, seed=seed, background_frames=1, masks=masks)
    write_synthetic_take(out, body, qs, rig, rate=rate, overwrite=True, options=opts)
    rng = np.random.default_rng(seed)
    for cam in rig.cameras:
        bg_dir = out / "background" / cam.name
        background = cv2.imread(str(sorted(bg_dir.iterdir())[0]), cv2.IMREAD_COLOR)
        w, h = cam.size
        ramp = np.linspace(200, 120, h)[:, None, None] * np.ones((1, w, 3))
        for i, q in enumerate(qs):
            mask = capsule_mask(body, q, cam)
            noise = rng.normal(0, 2.0, background.shape)
            image = np.where(mask[..., None] > 0, ramp, background) + noise
            name = f"{i:06d}.png"
            cv2.imwrite(str(out / "images" / cam.name / name), np.clip(image, 0, 255).astype(np.uint8))
            if masks:
                cv2.imwrite(str(out / "masks" / cam.name / name), mask)
