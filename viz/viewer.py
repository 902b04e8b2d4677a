"""meshcat viewer: the body's cones, the cameras, a ground grid, and tracked motion.

    viewer = Viewer(body, rig)          # starts a local meshcat server
    viewer.show(q)                      # one pose
    viewer.animate(qs, fps=30, truth=qs_true)   # an animation with meshcat's time slider
    viewer.save_html("run.html")        # one self-contained page that opens offline
    viewer.close()                      # stops the server (also on ``with Viewer(...)``)

Scene paths (meshcat): ``tracker/body/<part>``, ``tracker/truth/<part>`` (the ghost of the
ground truth), ``tracker/cameras/<camera>/{frustum,label}``, ``tracker/grid``. World Z-up,
metres, as everywhere in the library.
"""

from __future__ import annotations

import contextlib
import io
import os
import warnings
from pathlib import Path

import numpy as np

try:
    with warnings.catch_warnings():  # meshcat's server module uses a deprecated pyzmq ioloop
        warnings.simplefilter("ignore", DeprecationWarning)
        import meshcat
        import meshcat.animation as mc_animation
        import meshcat.geometry as mg
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise ImportError(f"viz.viewer needs meshcat ({exc}): pip install 'tracker[viz]'") from exc

from tracker.body.body import Body
from tracker.body.cone import ConeShape
from tracker.camera.camera import Camera
from tracker.camera.rig import Rig

ROOT = "tracker"
#: Colour of camera frustums and the ghost, 0xRRGGBB.
CAMERA_COLOUR = 0x202020
GHOST_COLOUR = 0x40D070
GRID_COLOUR = 0x9A9A9A


def rgb_to_hex(rgb) -> int:
    """0xRRGGBB of an RGB triple in [0, 1]."""
    r, g, b = (int(round(255 * float(np.clip(c, 0.0, 1.0)))) for c in rgb)
    return (r << 16) | (g << 8) | b


def cone_mesh(shape: ConeShape, n_theta: int = 32) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A shading-ready mesh of a closed cone, cone frame.

    Unlike ``ConeShape.mesh`` the side and the caps have their own vertices, so each gets its
    own normals (smooth side, flat caps).

    Returns:
        vertices: (V, 3) metres; normals: (V, 3) unit; faces: (T, 3) counter-clockwise from
        outside.
    """
    theta = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)
    bottom = shape.surface(theta, np.full(n_theta, shape.z1))
    top = shape.surface(theta, np.full(n_theta, shape.z2))
    side_n = shape.normal(theta, np.zeros(n_theta))
    side_n /= np.linalg.norm(side_n, axis=1, keepdims=True)
    i = np.arange(n_theta)
    j = (i + 1) % n_theta
    side = np.vstack([np.stack([i, j, n_theta + j], 1), np.stack([i, n_theta + j, n_theta + i], 1)])
    base = 2 * n_theta  # bottom cap ring, then its centre; top cap ring, then its centre
    cap_b = np.stack([np.full(n_theta, base + n_theta), base + j, base + i], 1)
    top0 = base + n_theta + 1
    cap_t = np.stack([np.full(n_theta, top0 + n_theta), top0 + i, top0 + j], 1)
    vertices = np.vstack([bottom, top, bottom, [[0, 0, shape.z1]], top, [[0, 0, shape.z2]]])
    down, up = np.tile([0.0, 0.0, -1.0], (n_theta + 1, 1)), np.tile([0.0, 0.0, 1.0], (n_theta + 1, 1))
    normals = np.vstack([side_n, side_n, down, up])
    return vertices, normals, np.vstack([side, cap_b, cap_t]).astype(np.uint32)


def frustum_lines(camera: Camera, depth: float = 0.3) -> np.ndarray:
    """(16, 3) segment end points of a camera's viewing pyramid, camera frame, metres: apex to
    the four image corners at ``depth``, and the image rectangle."""
    w, h = camera.size
    corners_px = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
    Kinv = np.linalg.inv(camera.K)
    corners = (np.c_[corners_px, np.ones(4)] @ Kinv.T) * depth
    segs = []
    for k in range(4):
        segs += [np.zeros(3), corners[k], corners[k], corners[(k + 1) % 4]]
    return np.array(segs)


def camera2world(camera: Camera) -> np.ndarray:
    """(4, 4) placement of the camera frame in the world (``R.T``, centre)."""
    T = np.eye(4)
    T[:3, :3] = camera.R.T
    T[:3, 3] = camera.center
    return T


def grid_lines(half: float, step: float = 0.5) -> np.ndarray:
    """(N, 3) segment end points of a square grid on z = 0, from -half to half metres."""
    ticks = np.arange(-half, half + 1e-9, step)
    segs = []
    for v in ticks:
        segs += [[v, -half, 0.0], [v, half, 0.0], [-half, v, 0.0], [half, v, 0.0]]
    return np.array(segs)


class NormalMeshGeometry(mg.Geometry):
    """A triangle mesh with per-vertex normals (meshcat's TriangularMeshGeometry has none)."""

    def __init__(self, vertices: np.ndarray, normals: np.ndarray, faces: np.ndarray):
        super().__init__()
        self.vertices = np.asarray(vertices, np.float32)
        self.normals = np.asarray(normals, np.float32)
        self.faces = np.asarray(faces, np.uint32)

    def lower(self, object_data):
        attrs = {
            "position": mg.pack_numpy_array(self.vertices.T),
            "normal": mg.pack_numpy_array(self.normals.T),
        }
        return {
            "uuid": self.uuid,
            "type": "BufferGeometry",
            "data": {"attributes": attrs, "index": mg.pack_numpy_array(self.faces.T)},
        }


class Sprite(mg.Object):
    """A three.js sprite: a quad that always faces the viewer."""

    _type = "Sprite"


class SpriteMaterial(mg.GenericMaterial):
    _type = "SpriteMaterial"


def text_sprite(text: str, font_size: int = 72) -> Sprite:
    """A sprite showing ``text`` (meshcat's canvas text texture, 1 x 1 m before scaling)."""
    texture = mg.GenericTexture(
        {"type": "_text", "text": text, "font_size": font_size, "font_face": "sans-serif"}
    )
    return Sprite(mg.Box([1e-3] * 3), SpriteMaterial(map=texture, transparent=True))


def _transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


class Viewer:
    """A meshcat view of a body, its cameras and its motion.

    Args:
        body: the body whose cones are drawn (one mesh per part, ``part_colours``).
        rig: cameras drawn as frustums with their names (optional).
        zmq_url: an existing meshcat server (e.g. ``tcp://127.0.0.1:6000``); None starts a
            local one, stopped by :meth:`close`.
        n_theta: vertices around each cone end.
        frustum_depth: depth of the drawn viewing pyramids, metres.
        grid: draw a ground grid (0.5 m cells) sized to the rig, and hide meshcat's own.
        truth_body: the body the ground truth refers to, for the ghost (default ``body``; a
            synthetic take's ``truth_body.urdf`` has the rendered subject's proportions).
    """

    def __init__(
        self,
        body: Body,
        rig: Rig | None = None,
        *,
        zmq_url: str | None = None,
        n_theta: int = 32,
        frustum_depth: float = 0.3,
        grid: bool = True,
        truth_body: Body | None = None,
    ):
        from tracker.synth.raycast import part_colours

        self.body = body
        self.truth_body = body if truth_body is None else truth_body
        if len(self.truth_body.cones) != len(body.cones) or self.truth_body.nq != body.nq:
            raise ValueError("truth_body: must have the same parts and nq as body")
        self.rig = rig
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL
            self.vis = meshcat.Visualizer(zmq_url=zmq_url)
        self._owns_server = zmq_url is None
        self._closed = False
        self.part_names = tuple(c.name for c in body.cones)
        self._n_theta = int(n_theta)
        self._meshes = [cone_mesh(c.shape, n_theta) for c in body.cones]
        self.colours = part_colours(body)
        self.has_truth = False
        self.vis[ROOT].delete()
        for name, (v, n, f), rgb in zip(self.part_names, self._meshes, self.colours, strict=True):
            material = mg.MeshLambertMaterial(color=rgb_to_hex(rgb))
            self.vis[f"{ROOT}/body/{name}"].set_object(NormalMeshGeometry(v, n, f), material)
        half = 3.0
        if rig is not None:
            self._add_cameras(rig, frustum_depth)
            half = max(half, float(np.ceil(max(np.linalg.norm(c.center[:2]) for c in rig.cameras) + 0.5)))
        self.vis["/Axes"].set_property("visible", False)
        self.vis["/Background"].set_property("top_color", [0.97, 0.97, 0.98])
        self.vis["/Background"].set_property("bottom_color", [0.80, 0.82, 0.85])
        if grid:
            self.vis["/Grid"].set_property("visible", False)
            self.vis[f"{ROOT}/grid"].set_object(
                mg.LineSegments(
                    mg.PointsGeometry(grid_lines(half).T.astype(np.float32)),
                    mg.LineBasicMaterial(color=GRID_COLOUR),
                )  # fmt: skip
            )
        self.show(body.neutral())
        reach = half - 0.5 if rig is not None else 2.5
        self.look_from([1.1 * reach, -0.8 * reach, 1.0 + 1.2 * reach], fov_deg=45.0)

    # --- scene -------------------------------------------------------------------------------
    def _add_cameras(self, rig: Rig, depth: float) -> None:
        for cam in rig.cameras:
            node = self.vis[f"{ROOT}/cameras/{cam.name}"]
            lines = frustum_lines(cam, depth).T.astype(np.float32)
            node["frustum"].set_object(
                mg.LineSegments(mg.PointsGeometry(lines), mg.LineBasicMaterial(color=CAMERA_COLOUR))
            )
            node["frustum"].set_transform(camera2world(cam))
            label = _transform(0.8 * np.eye(3), cam.center + [0.0, 0.0, 0.15])
            node["label"].set_object(text_sprite(cam.name))
            node["label"].set_transform(label)

    def add_truth(self, colour: int = GHOST_COLOUR, opacity: float = 0.2, inflate: float = 1.04) -> None:
        """Add the ghost of the ground truth: the same cones, translucent (``tracker/truth``),
        their cross-sections ``inflate`` times wider so that a perfect fit shows a thin shell
        rather than z-fighting."""
        for name, cone in zip(self.part_names, self.truth_body.cones, strict=True):
            s = cone.shape
            v, n, f = cone_mesh(ConeShape(s.a * inflate, s.b * inflate, s.k, s.z1, s.z2), self._n_theta)
            material = mg.MeshLambertMaterial(color=colour, opacity=opacity, transparent=True)
            material.properties["depthWrite"] = False
            self.vis[f"{ROOT}/truth/{name}"].set_object(NormalMeshGeometry(v, n, f), material)
        self.has_truth = True

    def look_from(self, eye_world, target_world=(0.0, 0.0, 1.0), fov_deg: float = 50.0) -> None:
        """Place meshcat's camera at ``eye_world`` (metres) looking at ``target_world``.

        meshcat's orbit controls always look at the page's origin, so the scene (everything
        under ``tracker/``) is shifted by ``-target_world`` on the page; the scene's own
        coordinates are unchanged.
        """
        target = np.asarray(target_world, float)
        eye = np.asarray(eye_world, float) - target
        self.vis[ROOT].set_transform(_transform(np.eye(3), -target))
        # the camera object lives in a Y-up frame: world (x, y, z) -> (x, z, -y)
        camera = self.vis["/Cameras/default/rotated/<object>"]
        camera.set_property("position", [float(eye[0]), float(eye[2]), float(-eye[1])])
        camera.set_property("fov", float(fov_deg))

    # --- poses -------------------------------------------------------------------------------
    def _cone_transforms(self, q: np.ndarray, body: Body | None = None) -> list[np.ndarray]:
        R, t = (body or self.body).cone_poses(np.asarray(q, float))
        return [_transform(Ri, ti) for Ri, ti in zip(R, t, strict=True)]

    def _check_q(self, qs: np.ndarray, what: str) -> np.ndarray:
        qs = np.asarray(qs, float)
        if qs.shape[-1] != self.body.nq:
            raise ValueError(
                f"{what}: expected configurations of size nq = {self.body.nq}, got shape {qs.shape}"
            )
        return qs

    def show(self, q: np.ndarray, truth: np.ndarray | None = None) -> None:
        """Pose the body at q (nq,), and the ghost at ``truth`` (nq,) if given."""
        q = self._check_q(q, "q")
        for name, T in zip(self.part_names, self._cone_transforms(q), strict=True):
            self.vis[f"{ROOT}/body/{name}"].set_transform(T)
        if truth is not None:
            truth = self._check_q(truth, "truth")
            if not self.has_truth:
                self.add_truth()
            for name, T in zip(self.part_names, self._cone_transforms(truth, self.truth_body), strict=True):
                self.vis[f"{ROOT}/truth/{name}"].set_transform(T)

    def animate(
        self,
        qs: np.ndarray,
        fps: float = 30.0,
        truth: np.ndarray | None = None,
        *,
        play: bool = True,
        repetitions: int = 1,
    ) -> mc_animation.Animation:
        """Send a meshcat animation of the motion (one key per frame, its time slider).

        Args:
            qs: (F, nq) configurations.
            fps: frames per second of the motion.
            truth: (F', nq) ground truth shown as a ghost (its first min(F, F') frames).
            play: start playing when a browser opens the page.
            repetitions: times the animation plays.

        Returns:
            the meshcat Animation sent.
        """
        qs = np.atleast_2d(self._check_q(qs, "qs"))
        if not np.isfinite(fps) or fps <= 0:
            raise ValueError(f"fps must be positive, got {fps}")
        anim = mc_animation.Animation(default_framerate=float(fps))
        paths = [("body", qs, self.body)]
        if truth is not None:
            truth = np.atleast_2d(self._check_q(truth, "truth"))[: len(qs)]
            if not self.has_truth:
                self.add_truth()
            paths.append(("truth", truth, self.truth_body))
        for group, motion, body in paths:
            for i, q in enumerate(motion):
                with anim.at_frame(self.vis, i) as frame:
                    for name, T in zip(self.part_names, self._cone_transforms(q, body), strict=True):
                        frame[f"{ROOT}/{group}/{name}"].set_transform(T)
        self.show(qs[0], truth[0] if truth is not None else None)
        self.vis.set_animation(anim, play=play, repetitions=int(repetitions))
        return anim

    # --- output ------------------------------------------------------------------------------
    @property
    def url(self) -> str:
        """The local page of the live viewer."""
        return self.vis.url()

    def static_html(self) -> str:
        """The scene (and animation) as one self-contained HTML page."""
        return self.vis.static_html()

    def save_html(self, path: str | os.PathLike) -> Path:
        """Write :meth:`static_html` to ``path``; it opens offline in any browser."""
        path = Path(path)
        path.write_text(self.static_html(), encoding="utf-8")
        return path

    def close(self) -> None:
        """Close the connection and stop the server this viewer started."""
        if self._closed:
            return
        self._closed = True
        window = self.vis.window
        with contextlib.suppress(Exception):
            window.zmq_socket.close(linger=0)
        proc = getattr(window, "server_proc", None)
        if self._owns_server and proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
            for stream in (proc.stdout, proc.stderr):
                if stream is not None:
                    stream.close()

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
