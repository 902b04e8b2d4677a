"""The world around the rendered body: a textured room, clutter, illumination drift, sensor noise.

The room is ray-cast once per camera: a floor (z = 0, tiles over a low-frequency colour
variation), a cylindrical wall around the world Z axis and a ceiling, each textured with value
noise evaluated at world coordinates, so the cameras see one consistent scene. Per-camera image
texture and clutter (random shapes) are drawn on top. The background is static across frames for
a given camera; only the global gain (illumination drift), the optional soft floor shadow of the
body and the sensor noise change from frame to frame. Everything is deterministic from
``SynthOptions.seed``.

Images are RGB in [0, 1] until :meth:`Scene.compose` turns them into 8-bit frames (BGR, as
OpenCV writes them, or grey).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from tracker.camera.camera import Camera
from tracker.camera.rig import Rig
from tracker.errors import OptionError
from tracker.synth.raycast import PosedCones
from tracker.synth.render import LIGHT, Render

#: Luma weights (ITU-R BT.601) for grey frames, RGB order.
LUMA = np.array([0.299, 0.587, 0.114], np.float32)
#: Room: wall radius (metres) at least this, and at least this factor times the farthest camera's
#: distance from the Z axis; wall height (metres).
ROOM_RADIUS, ROOM_MARGIN, WALL_HEIGHT = 8.0, 1.5, 3.5
#: Floor tiles: side and grout half-width, metres.
TILE, GROUT = 0.6, 0.006
#: The floor shadow is computed on a grid this many times coarser than the image.
SHADOW_STEP = 4


@dataclass(frozen=True)
class SynthOptions:
    """Options of a synthetic take; every random choice derives from ``seed``.

    Attributes:
        noise_sigma: standard deviation of the Gaussian sensor noise, grey levels (of 255),
            independent per pixel, channel and frame.
        clutter: number of random shapes drawn on each camera's background.
        illumination: amplitude of the global gain drift: the gain of frame f stays within
            ``1 +- illumination`` and varies smoothly (periods of 60 to 300 frames).
        background_frames: number of empty-scene frames written per camera (0: none).
        colour: True for colour (BGR PNG) frames, False for grey frames.
        seed: the seed of everything random (textures, clutter, drift, noise).
        shadow: strength of the soft shadow the body casts on the floor (0: none, 1: black).
        supersample: rays per pixel along each axis for the shaded image (anti-aliasing);
            silhouettes always come from the pixel-centre rays.
        masks: write the ray-cast silhouettes as ``masks/<camera>/``.
    """

    noise_sigma: float = 2.0
    clutter: int = 0
    illumination: float = 0.0
    background_frames: int = 0
    colour: bool = True
    seed: int = 0
    shadow: float = 0.0
    supersample: int = 1
    masks: bool = True

    def __post_init__(self) -> None:
        def bad(field: str, want: str) -> OptionError:
            return OptionError(f"SynthOptions.{field}", want, getattr(self, field))

        if not (math.isfinite(self.noise_sigma) and self.noise_sigma >= 0):
            raise bad("noise_sigma", "a finite number >= 0 (grey levels)")
        if not (math.isfinite(self.illumination) and 0 <= self.illumination < 1):
            raise bad("illumination", "a number in [0, 1)")
        if not (math.isfinite(self.shadow) and 0 <= self.shadow <= 1):
            raise bad("shadow", "a number in [0, 1]")
        for field, low in (("clutter", 0), ("background_frames", 0), ("seed", 0), ("supersample", 1)):
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise bad(field, f"an integer >= {low}")


def _noise(grid: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Periodic bicubic value noise: ``grid`` (gh, gw, ch) sampled at grid coordinates (u, v)."""
    out = cv2.remap(
        grid, u.astype(np.float32), v.astype(np.float32), cv2.INTER_CUBIC, borderMode=cv2.BORDER_WRAP
    )
    return out.reshape(*u.shape, grid.shape[2])


def _grid(rng: np.random.Generator, n: int, ch: int) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, (n, n, ch)).astype(np.float32)


class _Room:
    """The room's textures (shared by every camera of a rig)."""

    def __init__(self, rng: np.random.Generator, radius: float):
        self.radius = radius
        jitter = rng.uniform(-0.06, 0.06, (3, 3))
        self.floor_rgb = np.array([0.52, 0.47, 0.42]) + jitter[0]
        self.wall_rgb = np.array([0.62, 0.64, 0.66]) + jitter[1]
        self.ceiling_rgb = np.array([0.80, 0.80, 0.78]) + jitter[2]
        self.low = _grid(rng, 32, 1)  # brightness blotches, cells of 1.5 m
        self.hue = _grid(rng, 32, 3)  # a milder colour variation, same cells
        self.mid = _grid(rng, 64, 1)  # texture, cells of 8 cm (floor) or 25 cm (wall)
        self.tile = _grid(rng, 64, 1)  # one brightness per tile

    def colour(self, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        """(H, W, 3) RGB of the room seen by the camera, and (H, W, 2) floor points (x, y),
        metres (NaN where the ray does not meet the floor first)."""
        d = camera.pixel_rays_world()
        C = camera.center
        H, W = d.shape[:2]
        focal = float(camera.K[0, 0])
        # wall: C_xy + s d_xy on the circle of the room's radius (camera inside: one root > 0)
        a = d[..., 0] ** 2 + d[..., 1] ** 2
        b = C[0] * d[..., 0] + C[1] * d[..., 1]
        c = C[0] ** 2 + C[1] ** 2 - self.radius**2
        with np.errstate(divide="ignore", invalid="ignore"):
            s_wall = np.where(a > 1e-12, (-b + np.sqrt(np.maximum(b * b - a * c, 0.0))) / a, np.inf)
            s_floor = np.where(d[..., 2] < -1e-9, -C[2] / d[..., 2], np.inf)
        s_floor = np.where(s_floor > 0, s_floor, np.inf)
        floor = s_floor <= s_wall
        z_wall = C[2] + s_wall * d[..., 2]
        ceiling = ~floor & ((z_wall > WALL_HEIGHT) | ~np.isfinite(s_wall))
        wall = ~floor & ~ceiling
        rgb = np.empty((H, W, 3), np.float32)

        # floor: tiles with soft grout lines (widened to the pixel footprint against aliasing)
        s = np.where(floor, s_floor, 0.0)
        x, y = C[0] + s * d[..., 0], C[1] + s * d[..., 1]
        footprint = s / focal / np.maximum(np.abs(d[..., 2]), 0.05)
        tx, ty = x / TILE, y / TILE
        edge = TILE * np.minimum(
            np.minimum(tx - np.floor(tx), np.ceil(tx) - tx), np.minimum(ty - np.floor(ty), np.ceil(ty) - ty)
        )
        width = np.maximum(GROUT, footprint)
        grout = (GROUT / width) * np.exp(-((edge / width) ** 2))
        tile = _noise(self.tile, np.floor(tx) + 0.5, np.floor(ty) + 0.5)[..., 0]
        fade = np.clip(0.08 / np.maximum(2 * footprint, 1e-9), 0, 1)
        mid = _noise(self.mid, x / 0.08, y / 0.08)[..., 0] * fade
        low = self._low(x / 1.5, y / 1.5)
        shade = (1 + 0.10 * tile + 0.08 * mid - 0.45 * grout)[..., None]
        rgb_floor = self.floor_rgb * low * shade

        # wall: (arc length, height) texture; ceiling: plain with a slow variation
        sw = np.where(wall, s_wall, 0.0)
        px, py, pz = C[0] + sw * d[..., 0], C[1] + sw * d[..., 1], z_wall
        arc = np.arctan2(py, px) * self.radius
        fade_w = np.clip(0.25 / np.maximum(2 * sw / focal, 1e-9), 0, 1)
        low_w = self._low(arc / 1.5 + 7.3, pz / 1.5 + 11.1, 1.6)
        mid_w = _noise(self.mid, arc / 0.25 + 17.0, pz / 0.25)[..., 0] * fade_w
        rgb_wall = self.wall_rgb * low_w * (1 + 0.08 * mid_w)[..., None]
        rgb_ceiling = self.ceiling_rgb * self._low(d[..., 0] * 3 + 3.3, d[..., 1] * 3 + 5.5, 0.4)

        rgb[floor] = rgb_floor[floor]
        rgb[wall] = rgb_wall[wall]
        rgb[ceiling] = rgb_ceiling[ceiling]
        xy = np.where(floor[..., None], np.stack([x, y], axis=-1), np.nan).astype(np.float32)
        return rgb, xy

    def _low(self, u: np.ndarray, v: np.ndarray, contrast: float = 1.0) -> np.ndarray:
        """(..., 3) factor around 1: low-frequency brightness (+-20 %) and colour (+-6 %)."""
        lum = _noise(self.low, u, v)
        hue = _noise(self.hue, u + 13.7, v + 5.1)
        return 1 + contrast * (0.2 * lum + 0.06 * hue)


def _draw_clutter(rgb: np.ndarray, rng: np.random.Generator, n: int) -> None:
    """Draw n random anti-aliased shapes (ellipses, rectangles, polygons) on rgb, in place."""
    H, W = rgb.shape[:2]
    for _ in range(n):
        kind = rng.integers(3)
        centre = rng.uniform([0, 0], [W, H])
        size = rng.uniform(0.04, 0.2) * H
        mask = np.zeros((H, W), np.uint8)
        if kind == 0:
            axes = (max(int(size), 1), max(int(size * rng.uniform(0.3, 1.0)), 1))
            cv2.ellipse(
                mask, tuple(int(c) for c in centre), axes, rng.uniform(0, 180), 0, 360, 255, -1, cv2.LINE_AA
            )
        else:
            k = 4 if kind == 1 else int(rng.integers(3, 7))
            angles = (
                np.sort(rng.uniform(0, 2 * np.pi, k))
                if kind == 2
                else np.arange(4) * np.pi / 2 + rng.uniform(0, 1)
            )
            radii = size * (rng.uniform(0.5, 1.0, k) if kind == 2 else np.ones(k))
            pts = centre + np.stack(
                [radii * np.cos(angles), radii * np.sin(angles) * rng.uniform(0.4, 1.0)], 1
            )
            cv2.fillPoly(mask, [np.round(pts * 16).astype(np.int32)], 255, cv2.LINE_AA, shift=4)
        colour = rng.uniform(0.08, 0.92, 3).astype(np.float32)
        slope = rng.normal(size=2)
        x, y, w, h = cv2.boundingRect(mask)
        if w == 0 or h == 0:
            continue
        box = (slice(y, y + h), slice(x, x + w))
        alpha = (mask[box].astype(np.float32) / 255.0)[..., None]
        # a linear shading across the shape, so that clutter is not flat either
        gy, gx = np.mgrid[y : y + h, x : x + w]
        ramp = 1 + 0.25 * ((gx - centre[0]) * slope[0] + (gy - centre[1]) * slope[1]) / (size * 3)
        rgb[box] = rgb[box] * (1 - alpha) + alpha * np.clip(colour * ramp[..., None], 0, 1)


class Scene:
    """The static scene of a rig, and the per-frame compositing of renders into camera frames.

    Args:
        rig: the cameras (their order gives the per-camera random streams).
        options: the synthetic-take options.
    """

    def __init__(self, rig: Rig, options: SynthOptions):
        self.rig = rig
        self.options = options
        seed = int(options.seed)
        far = max(float(np.hypot(*cam.center[:2])) for cam in rig)
        room = _Room(np.random.default_rng([seed, 0]), max(ROOM_RADIUS, ROOM_MARGIN * far))
        self._backgrounds, self._floor, self._floor_coarse = [], [], []
        for j, cam in enumerate(rig):
            rng = np.random.default_rng([seed, 1, j])
            rgb, xy = room.colour(cam)
            fine = cv2.GaussianBlur(rng.normal(0, 1, rgb.shape[:2]).astype(np.float32), (0, 0), 1.0)
            rgb *= (1 + 0.03 * fine)[..., None]
            _draw_clutter(rgb, rng, int(options.clutter))
            np.clip(rgb, 0, 1, out=rgb)
            self._backgrounds.append(rgb)
            self._floor.append(xy)
            H, W = xy.shape[:2]
            coarse = cv2.resize(
                xy, (-(-W // SHADOW_STEP), -(-H // SHADOW_STEP)), interpolation=cv2.INTER_NEAREST
            )
            self._floor_coarse.append(coarse)
        drift = np.random.default_rng([seed, 2])
        self._periods = drift.uniform(60, 300, 3)
        self._phases = drift.uniform(0, 2 * np.pi, 3)

    def background(self, camera: int) -> np.ndarray:
        """(H, W, 3) float32 RGB in [0, 1]: the empty scene seen by camera ``camera`` (index)."""
        return self._backgrounds[camera]

    def gain(self, frame: int) -> float:
        """Global illumination gain of frame ``frame`` (any integer; background frames use
        negative ones), within ``1 +- options.illumination``."""
        waves = np.sin(2 * np.pi * frame / self._periods + self._phases)
        return float(1 + self.options.illumination * waves.mean())

    def shadow(self, camera: int, cones: PosedCones, light=LIGHT) -> np.ndarray | None:
        """(H, W) float32 attenuation of the floor by the body's soft shadow (1: unshadowed), or
        None when ``options.shadow`` is 0. Each cone casts a blurred capsule along the light."""
        if self.options.shadow <= 0:
            return None
        ell = np.asarray(light, float) / np.linalg.norm(light)
        P = cones.params
        ends = np.stack([cones.t + cones.R[:, :, 2] * z[:, None] for z in (P.z1, P.z2)], axis=1)  # (C, 2, 3)
        on_floor = (ends - (ends[..., 2:] / ell[2]) * ell)[..., :2]  # projected along the light
        width = np.maximum(P.a, P.b) * np.maximum(1 + P.k * P.z1, 1 + P.k * P.z2)
        blur = width + 0.02 + 0.12 * np.maximum(ends[..., 2].mean(axis=1), 0)  # softer when higher
        xy = self._floor_coarse[camera]
        lo, hi = on_floor.min(axis=(0, 1)) - 3 * blur.max(), on_floor.max(axis=(0, 1)) + 3 * blur.max()
        near = np.isfinite(xy[..., 0]) & np.all((xy >= lo) & (xy <= hi), axis=-1)
        out = np.ones(xy.shape[:2], np.float32)
        H, W = self._floor[camera].shape[:2]
        if not near.any():
            return np.ones((H, W), np.float32)
        p = xy[near].astype(float)  # (n, 2)
        A, B = on_floor[:, 0], on_floor[:, 1]  # (C, 2)
        AB = B - A
        u = np.clip(((p[:, None] - A[None]) * AB[None]).sum(-1) / np.maximum((AB * AB).sum(-1), 1e-12), 0, 1)
        dist2 = (((A[None] + u[..., None] * AB[None]) - p[:, None]) ** 2).sum(-1)  # (n, C)
        lit = np.prod(1 - 0.8 * np.exp(-0.5 * dist2 / blur[None] ** 2), axis=1)
        out[near] = 1 - self.options.shadow * (1 - lit)
        # the shadow is smooth: computed on a grid SHADOW_STEP times coarser, then upsampled
        full = cv2.resize(out, (W, H), interpolation=cv2.INTER_LINEAR)
        return np.where(np.isfinite(self._floor[camera][..., 0]), full, np.float32(1.0))

    def compose(
        self, camera: int, frame: int, render: Render | None, cones: PosedCones | None = None
    ) -> np.ndarray:
        """One 8-bit camera frame: the body's render over the background, gain, noise.

        Args:
            camera: camera index in the rig.
            frame: frame index (drives the gain and the noise stream); use
                :meth:`background_frame` for empty-scene frames.
            render: the body's render in this camera, or None for the empty scene.
            cones: the posed cones (for the floor shadow).

        Returns:
            (H, W, 3) BGR uint8 when ``options.colour``, else (H, W) grey uint8.
        """
        return self._compose(camera, frame, render, cones, stream=3)

    def background_frame(self, camera: int, index: int) -> np.ndarray:
        """Empty-scene frame ``index`` (0-based) of a camera: the background with its own gain
        (frames before the take: gain at ``index - background_frames``) and noise."""
        return self._compose(
            camera, index - int(self.options.background_frames), None, None, stream=4, key=index
        )

    def _compose(self, camera, frame, render, cones, stream, key=None) -> np.ndarray:
        rgb = self._backgrounds[camera]
        if render is not None:
            shadow = self.shadow(camera, cones) if cones is not None else None
            bg = rgb if shadow is None else rgb * shadow[..., None]
            rgb = bg * (1 - render.coverage)[..., None] + render.image
        opts = self.options
        rng = np.random.default_rng([int(opts.seed), stream, camera, frame if key is None else key])
        scale = np.float32(255.0 * self.gain(frame))
        if opts.colour:
            img = rgb[..., ::-1] * scale  # BGR
        else:
            img = rgb @ LUMA * scale
        if opts.noise_sigma > 0:
            img = img + rng.standard_normal(img.shape, dtype=np.float32) * np.float32(opts.noise_sigma)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)
