"""meshcat viewer: a local server gets the scene and an animation; save_html writes a page that
holds them (decoded back from the page's embedded commands)."""

from __future__ import annotations

import base64
import re
import sys

import numpy as np
import pytest

pytest.importorskip("meshcat", reason="meshcat is the viz extra: pip install 'tracker[viz]'")
umsgpack = pytest.importorskip("umsgpack")

from tracker.body import Body  # noqa: E402
from tracker.camera.rig import Rig  # noqa: E402
from viz.viewer import Viewer  # noqa: E402

FRAMES = 4


@pytest.fixture(scope="module")
def body() -> Body:
    return Body.from_urdf(None)


@pytest.fixture(scope="module")
def rig() -> Rig:
    return Rig.ring(3, (160, 120))


@pytest.fixture(scope="module")
def motion(body) -> np.ndarray:
    rng = np.random.default_rng(2)
    q0 = body.neutral()
    qs = np.stack([q0] * FRAMES)
    qs[:, 0] = np.linspace(0.0, 0.3, FRAMES)  # walk forward
    qs[:, 7:] = np.clip(qs[:, 7:] + rng.normal(0, 0.2, (FRAMES, body.nq - 7)), body.lower[7:], body.upper[7:])
    return qs


@pytest.fixture(scope="module")
def viewer(body, rig):
    """A Viewer with its own meshcat server subprocess, stopped by the finalizer."""
    v = Viewer(body, rig)
    yield v
    v.close()
    assert v.vis.window.server_proc.poll() is not None, "the meshcat server is still running"


def page_commands(html: str) -> list[dict]:
    """The meshcat commands embedded in a static page, decoded."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def test_server_runs_locally_and_gives_a_url(viewer):
    assert viewer.vis.window.server_proc.poll() is None
    assert viewer.url.startswith("http://127.0.0.1:")


def test_saved_page_holds_the_scene_and_the_animation(tmp_path, viewer, body, rig, motion):
    viewer.animate(motion, fps=25.0, truth=motion[::-1], play=False)
    path = viewer.save_html(tmp_path / "run.html")
    html = path.read_text(encoding="utf-8")
    assert "MeshCat.Viewer" in html and len(html) > 100_000  # the viewer's script is inlined
    commands = page_commands(html)
    objects = {c["path"] for c in commands if c["type"] == "set_object"}
    parts = [c.name for c in body.cones]
    for part in parts:
        assert f"/meshcat/tracker/body/{part}" in objects
        assert f"/meshcat/tracker/truth/{part}" in objects
    for cam in rig.names:
        assert f"/meshcat/tracker/cameras/{cam}/frustum" in objects
        assert f"/meshcat/tracker/cameras/{cam}/label" in objects
    assert "/meshcat/tracker/grid" in objects
    # the meshes carry their part colours (the renderer's palette)
    from tracker.synth.raycast import part_colours

    torso = next(c for c in commands if c["type"] == "set_object" and c["path"].endswith("/body/torso"))
    colour = torso["object"]["materials"][0]["color"]
    rgb = part_colours(body)[parts.index("torso")]
    assert colour == (round(255 * rgb[0]) << 16) | (round(255 * rgb[1]) << 8) | round(255 * rgb[2])

    animations = [c for c in commands if c["type"] == "set_animation"]
    assert len(animations) == 1
    clips = {a["path"]: a["clip"] for a in animations[0]["animations"]}
    assert animations[0]["options"]["play"] is False
    for part in parts:
        clip = clips[f"/meshcat/tracker/body/{part}"]
        assert clip["fps"] == 25.0
        tracks = {t["name"]: t for t in clip["tracks"]}
        assert set(tracks) == {".position", ".quaternion"}
        assert [k["time"] for k in tracks[".position"]["keys"]] == list(range(FRAMES))
    # keyframe values are the cone poses of each frame
    R, t = body.cone_poses(motion[2])
    i = parts.index("thigh_l")
    keys = {t_["name"]: t_["keys"] for t_ in clips["/meshcat/tracker/body/thigh_l"]["tracks"]}
    np.testing.assert_allclose(keys[".position"][2]["value"], t[i], atol=1e-9)
    x, y, z, w = keys[".quaternion"][2]["value"]
    from scipy.spatial.transform import Rotation

    np.testing.assert_allclose(Rotation.from_quat([x, y, z, w]).as_matrix(), R[i], atol=1e-9)
    # the ghost follows the truth motion, not the tracked one
    ghost = {t_["name"]: t_["keys"] for t_ in clips["/meshcat/tracker/truth/thigh_l"]["tracks"]}
    np.testing.assert_allclose(ghost[".position"][0]["value"], body.cone_poses(motion[-1])[1][i], atol=1e-9)


def test_show_sets_the_cone_transforms(tmp_path, viewer, body, motion):
    viewer.show(motion[1])
    commands = page_commands(viewer.static_html())
    transforms = {c["path"]: c["matrix"] for c in commands if c["type"] == "set_transform"}
    R, t = body.cone_poses(motion[1])
    i = [c.name for c in body.cones].index("head")
    T = np.asarray(transforms["/meshcat/tracker/body/head"], float).reshape(4, 4).T  # column-major
    np.testing.assert_allclose(T[:3, :3], R[i], atol=1e-6)
    np.testing.assert_allclose(T[:3, 3], t[i], atol=1e-6)


def test_viewer_rejects_configurations_of_the_wrong_size(viewer, body):
    with pytest.raises(ValueError, match="nq = 41"):
        viewer.show(np.zeros(body.nq - 1))
    with pytest.raises(ValueError, match="fps"):
        viewer.animate(np.stack([body.neutral()] * 2), fps=0)


def test_importing_viz_loads_neither_meshcat_nor_matplotlib():
    import subprocess

    code = "import viz, sys; print(any(m.split('.')[0] in ('meshcat', 'matplotlib') for m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
