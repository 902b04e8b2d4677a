"""Realistic test bodies: a skinned triangle mesh in motion, and its rendering per camera.

A ``MeshMotion`` is a posed mesh per frame (vertices, triangles, a base colour per triangle)
with its own skeleton's joint centres as the truth: a body the tracker did not design (a torso
that is no ellipse, shoulders, a belly, feet, clothing, hair). ``render_mesh`` draws it into one
camera as a ``tracker.synth.render.Render``, so that the scene (background, gain, noise) and
the take writer treat it as they treat the cones:

- a z-buffer over ``s x s`` samples per pixel (``tracker.synth.mesh_kernel``): the coverage and
  the colour are averaged over the samples (anti-aliased edges), the label and the depth are
  the pixel-centre sample's (``s`` odd);
- vertices projected by the camera model, distortion included (triangles stay straight between
  their distorted corners: the shipped meshes' edges are 2-30 mm, under a pixel's bend);
- soft shading: the key, ambient and sky light of ``tracker.synth.render.shade`` at each
  vertex's normal (area-weighted over its triangles), interpolated across each triangle.

File format (``.npz``, ``load_mesh_motion``): ``faces`` (T, 3) int, ``face_bgr`` (T, 3) uint8,
``truth`` (F, K, 3) metres and ``markers`` (K,) their names, ``rate`` Hz, optional ``meta``
(JSON text); the vertices either as ``verts`` (F, V, 3) metres, or compact as ``verts_f16``
(F, V, 3) float16 offsets from ``origin`` (F, 3) float64 metres. World frame Z-up, metres.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from tracker.camera.camera import Camera
from tracker.errors import FormatError
from tracker.synth.mesh_kernel import NEAR_M, rasterize
from tracker.synth.render import LIGHT, Render, shade

#: Samples per pixel along each axis of a mesh render (odd: the centre sample is the pixel's).
MESH_SUPERSAMPLE = 3


@dataclass(frozen=True, eq=False)
class MeshMotion:
    """A triangle mesh posed at every frame of a motion, with its skeleton's joints.

    Attributes:
        verts: (F, V, 3) float32 vertex positions per frame, metres, world Z-up.
        faces: (T, 3) int32 vertex indices, outward-facing (counter-clockwise seen from outside).
        face_rgb: (T, 3) float32 RGB base colour in [0, 1] per triangle.
        truth: (F, K, 3) float64 joint centres of the mesh's own skeleton, metres.
        markers: the K joint names (the motion clips' marker names).
        rate: frames per second, Hz.
        meta: what the file says of the body (shape, height, mass, origin), may be empty.
    """

    verts: np.ndarray
    faces: np.ndarray
    face_rgb: np.ndarray
    truth: np.ndarray
    markers: tuple[str, ...]
    rate: float
    meta: dict

    @property
    def n_frames(self) -> int:
        return len(self.verts)

    def frames(self, indices) -> MeshMotion:
        """The motion at these frame indices only."""
        idx = np.asarray(indices, int)
        return MeshMotion(self.verts[idx], self.faces, self.face_rgb, self.truth[idx], self.markers,
                          self.rate, self.meta)  # fmt: skip

    def vertex_normals(self, frame: int) -> np.ndarray:
        """(V, 3) unit outward normals at frame ``frame``: each vertex's triangle normals
        weighted by their areas."""
        V = self.verts[frame].astype(np.float64)
        f = self.faces
        n = np.cross(V[f[:, 1]] - V[f[:, 0]], V[f[:, 2]] - V[f[:, 0]])  # 2 x area, outward
        out = np.zeros_like(V)
        for k in range(3):
            np.add.at(out, f[:, k], n)
        norm = np.linalg.norm(out, axis=1, keepdims=True)
        return out / np.where(norm > 0, norm, 1.0)


def _field(data, path: Path, name: str, dims: int, dtype_kind: str) -> np.ndarray:
    if name not in data.files:
        raise FormatError(f"{path}: no array {name!r} (a mesh motion needs {name})")
    a = data[name]
    if a.ndim != dims or a.dtype.kind not in dtype_kind:
        raise FormatError(f"{path}: {name} has shape {a.shape} and dtype {a.dtype}, expected {dims} axes")
    return a


def load_mesh_motion(path: str | os.PathLike) -> MeshMotion:
    """Read a mesh motion ``.npz`` (module docstring: the arrays).

    Raises:
        FormatError: naming the file and the array that is missing, malformed or inconsistent.
    """
    path = Path(path)
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise FormatError(f"{path}: not a readable .npz file ({e})") from None
    with data:
        if "verts" in data.files:
            verts = _field(data, path, "verts", 3, "f").astype(np.float32)
        else:
            offsets = _field(data, path, "verts_f16", 3, "f")
            origin = _field(data, path, "origin", 2, "f")
            if origin.shape != (len(offsets), 3):
                raise FormatError(f"{path}: origin has shape {origin.shape}, expected ({len(offsets)}, 3)")
            verts = (offsets.astype(np.float64) + origin[:, None, :]).astype(np.float32)
        faces = _field(data, path, "faces", 2, "iu").astype(np.int32)
        bgr = _field(data, path, "face_bgr", 2, "iu")
        truth = _field(data, path, "truth", 3, "f").astype(np.float64)
        markers = tuple(str(m) for m in _field(data, path, "markers", 1, "U"))
        rate = float(data["rate"]) if "rate" in data.files else float("nan")
        meta = json.loads(str(data["meta"])) if "meta" in data.files else {}
    F, V = verts.shape[:2]
    problems = []
    if verts.shape[2] != 3 or F == 0:
        problems.append(f"verts has shape {verts.shape}, expected (frames >= 1, vertices, 3)")
    if faces.shape[1:] != (3,) or len(faces) == 0 or faces.min() < 0 or faces.max() >= V:
        problems.append(f"faces must be (T, 3) indices in 0..{V - 1}")
    if bgr.shape != (len(faces), 3):
        problems.append(f"face_bgr has shape {bgr.shape}, expected ({len(faces)}, 3)")
    if truth.shape != (F, len(markers), 3):
        problems.append(
            f"truth has shape {truth.shape}, expected ({F}, {len(markers)}, 3) (frames, markers, 3)"
        )
    if not (np.isfinite(rate) and rate > 0):
        problems.append(f"rate must be a positive number of Hz, got {rate}")
    if not (np.all(np.isfinite(verts)) and np.all(np.isfinite(truth))):
        problems.append("verts and truth must be finite")
    if problems:
        raise FormatError(f"{path}: " + "; ".join(problems))
    rgb = (bgr[:, ::-1].astype(np.float32) / 255.0).copy()
    return MeshMotion(verts, faces, rgb, truth, markers, rate, meta)


def render_mesh(
    mesh: MeshMotion,
    frame: int,
    camera: Camera,
    *,
    supersample: int = MESH_SUPERSAMPLE,
    light=LIGHT,
    normals: np.ndarray | None = None,
) -> Render:
    """Rasterise the mesh at ``frame`` into one camera (module docstring: the method).

    Args:
        mesh: the mesh motion.
        frame: its frame index.
        camera: the camera, distortion included.
        supersample: s, odd, samples per pixel along each axis.
        light: (3,) direction towards the key light, world frame.
        normals: (V, 3) ``mesh.vertex_normals(frame)``, computed once for several cameras.

    Returns:
        the Render: labels 0 on the body and -1 elsewhere (the pixel-centre sample), depth in
        metres along the pixel-centre ray, the premultiplied shaded image and the coverage.
    """
    s = int(supersample)
    if s < 1 or s % 2 == 0:
        raise ValueError(f"supersample must be an odd positive integer, got {supersample!r}")
    V = mesh.verts[frame].astype(np.float64)
    n = mesh.vertex_normals(frame) if normals is None else normals
    intensity = shade(n, np.ones_like(n), light)[:, 0].astype(np.float32)
    depth = V @ camera.R[2] + camera.t[2]
    pixels = camera.project(V)  # distortion included
    w, h = camera.size
    labels = np.full((h, w), -1, np.int16)
    depth_ray = np.full((h, w), np.inf, np.float32)
    image = np.zeros((h, w, 3), np.float32)
    coverage = np.zeros((h, w), np.float32)
    ahead = depth >= NEAR_M
    if not ahead.any():
        return Render(labels, depth_ray, image, coverage)
    # the buffers cover the body's box only: the cost follows its image area, not the image's
    lo = np.floor(pixels[ahead].min(axis=0)).astype(int) - 1
    hi = np.ceil(pixels[ahead].max(axis=0)).astype(int) + 2
    x0, y0 = max(lo[0], 0), max(lo[1], 0)
    x1, y1 = min(hi[0], w), min(hi[1], h)
    if x0 >= x1 or y0 >= y1:
        return Render(labels, depth_ray, image, coverage)
    bw, bh = x1 - x0, y1 - y0
    px = (pixels - (x0, y0)) * s + (s - 1) / 2.0  # pixel (x0, y0)'s centre is sample ((s-1)/2, (s-1)/2)
    zbuf = np.full((bh * s, bw * s), np.inf)
    rgb = np.zeros((bh * s, bw * s, 3), np.float32)
    face_id = np.full((bh * s, bw * s), -1, np.int32)
    rasterize(px, depth, intensity, mesh.faces, mesh.face_rgb, zbuf, rgb, face_id)
    box = (slice(y0, y1), slice(x0, x1))
    # INTER_AREA at an integer factor is the mean of each pixel's s x s samples
    covered = (face_id >= 0).astype(np.float32)
    coverage[box] = covered if s == 1 else cv2.resize(covered, (bw, bh), interpolation=cv2.INTER_AREA)
    image[box] = rgb if s == 1 else cv2.resize(rgb, (bw, bh), interpolation=cv2.INTER_AREA)
    c = s // 2
    centre = face_id[c::s, c::s]
    labels[box] = np.where(centre >= 0, 0, -1)
    cos = camera.pixel_rays_world()[box] @ camera.R[2]  # the ray's angle to the optical axis
    depth_ray[box] = np.where(centre >= 0, zbuf[c::s, c::s] / cos, np.inf)
    return Render(labels, depth_ray, image, coverage)
