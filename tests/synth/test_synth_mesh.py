"""The realistic test body: mesh motions, their renderer, mesh takes, and their evaluation."""

from __future__ import annotations

import hashlib
import json

import cv2
import numpy as np
import pytest

from tracker.camera import Rig
from tracker.cli import main
from tracker.errors import FormatError, OptionError
from tracker.synth.mesh import load_mesh_motion, render_mesh
from tracker.synth.mesh_take import SHIPPED_MESHES, centred_mesh, shipped_mesh, synthesise_mesh_take
from tracker.synth.rigs import irregular_rig


@pytest.fixture(scope="module")
def walk_mesh():
    return centred_mesh(load_mesh_motion(shipped_mesh("walk_female_shirt")).frames(range(0, 39, 12)))


def _fillpoly_mask(mesh, frame, camera, fine: int = 9):
    """The same mesh rasterised independently: every front triangle filled by OpenCV on a grid
    ``fine`` times finer, read at the pixel centres (no z-buffer: a silhouette needs none).
    OpenCV's fill also takes the pixels its edges touch: at 9x finer that band is 0.06 px wide,
    about 0.5% of a VGA silhouette's area, inside the 1% IoU tolerance."""
    V = mesh.verts[frame].astype(float)
    pix = camera.project(V)
    depth = V @ camera.R[2] + camera.t[2]
    tris = mesh.faces[(depth[mesh.faces] > 0.05).all(axis=1)]
    w, h = camera.size
    grid = np.zeros((h * fine, w * fine), np.uint8)
    shift = 4
    pts = np.rint((pix[tris] * fine + (fine - 1) / 2) * (1 << shift)).astype(np.int32)
    for tri in pts:  # one call per triangle: fillPoly on many overlapping polygons is even-odd
        cv2.fillConvexPoly(grid, tri, 255, lineType=cv2.LINE_8, shift=shift)
    return grid[fine // 2 :: fine, fine // 2 :: fine] > 0


@pytest.mark.parametrize("mesh_name", SHIPPED_MESHES)
def test_the_shipped_meshes_load_with_their_truth(mesh_name):
    m = load_mesh_motion(shipped_mesh(mesh_name))
    assert m.verts.shape[1:] == (13718, 3) and m.faces.shape == (26972, 3)
    assert (
        m.truth.shape == (m.n_frames, 17, 3)
        and m.markers[0] == "Hip"
        and m.rate == pytest.approx(30, abs=0.01)
    )
    assert 1.6 < m.meta["height_m"] < 2.1
    # the body is closed and its triangles face outward: a positive volume near its mass / 1000 kg/m^3
    V, F = m.verts[0].astype(float), m.faces
    volume = np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6
    assert volume == pytest.approx(m.meta["mass_kg"] / 1000, rel=0.15)


def test_every_truth_joint_projects_inside_the_rendered_silhouette(walk_mesh):
    """Joint centres lie inside the body: their images lie inside the mask in every view (the
    big toes, taken from the surface, within 2 px of it)."""
    rig = irregular_rig(size=(320, 240))
    toes = [walk_mesh.markers.index(n) for n in ("RBigToe", "LBigToe")]
    for f in range(walk_mesh.n_frames):
        for cam in rig:
            mask = render_mesh(walk_mesh, f, cam).mask
            outside = cv2.distanceTransform(np.where(mask, 0, 255).astype(np.uint8), cv2.DIST_L2, 5)
            uv = np.rint(cam.project(walk_mesh.truth[f])).astype(int)
            d = outside[uv[:, 1], uv[:, 0]]
            body = np.delete(d, toes)
            assert body.max() == 0, (f, cam.name, d)
            assert d[toes].max() <= 2.0, (f, cam.name, d[toes])


def test_the_silhouette_matches_an_independent_rasterisation(walk_mesh):
    """Within 1% IoU of OpenCV's fillPoly of the same projected triangles (distortion included:
    irregular_rig's lenses)."""
    for cam in irregular_rig(size=(640, 480))[:3]:
        for f in (0, walk_mesh.n_frames - 1):
            ours = render_mesh(walk_mesh, f, cam).mask
            ref = _fillpoly_mask(walk_mesh, f, cam)
            iou = (ours & ref).sum() / (ours | ref).sum()
            assert iou > 0.99, (cam.name, f, iou)


def test_the_render_is_anti_aliased_and_shaded(walk_mesh):
    cam = Rig.ring(4, (320, 240))[0]
    r = render_mesh(walk_mesh, 0, cam)
    edge = (r.coverage > 0) & (r.coverage < 1)
    assert edge.sum() > 0.2 * cv2.Canny(r.mask.astype(np.uint8) * 255, 1, 1).astype(bool).sum()
    assert np.all(r.image <= r.coverage[..., None] + 1e-6)  # premultiplied by the coverage
    skin = r.image[r.coverage == 1].mean(axis=1)
    assert skin.std() > 0.02  # shaded, not flat
    assert np.isfinite(r.depth[r.mask]).all() and np.isinf(r.depth[~r.mask]).all()


def _digest(folder):
    h = hashlib.sha256()
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            h.update(p.relative_to(folder).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def test_the_same_seed_gives_byte_identical_mesh_takes(tmp_path, walk_mesh):
    kw = dict(cameras=3, size=(160, 120), frames=2, seed=3)
    synthesise_mesh_take(walk_mesh, tmp_path / "a", **kw)
    synthesise_mesh_take(walk_mesh, tmp_path / "b", **kw)
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    synthesise_mesh_take(walk_mesh, tmp_path / "c", **{**kw, "seed": 4})
    assert _digest(tmp_path / "a") != _digest(tmp_path / "c")


def test_a_malformed_mesh_file_names_the_file_and_the_array(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, verts=np.zeros((2, 4, 3), np.float32), faces=np.array([[0, 1, 9]], np.int32),
             face_bgr=np.zeros((1, 3), np.uint8), truth=np.zeros((2, 1, 3)), markers=np.array(["Hip"]),
             rate=np.array(30.0))  # fmt: skip
    with pytest.raises(FormatError, match=r"bad\.npz: faces must be"):
        load_mesh_motion(bad)
    np.savez(tmp_path / "nofaces.npz", verts=np.zeros((2, 4, 3), np.float32))
    with pytest.raises(FormatError, match=r"nofaces\.npz: no array 'faces'"):
        load_mesh_motion(tmp_path / "nofaces.npz")
    with pytest.raises(OptionError, match="--mesh"):
        shipped_mesh("no_such_mesh")


def test_a_mesh_take_tracks_with_a_finite_error_below_the_bound(tmp_path, capsys):
    """synth --mesh, track from the truth's first frame, eval: the figures the issue names
    (MPJPE, offset-free, floor) are finite, and MPJPE stays below 45 mm on 4 small frames of
    4 VGA-quarter views (it is 20-30 mm here; the default tracker scores 47-69 mm on whole
    takes of these bodies, 28-34 mm on their first frame)."""
    take, out = tmp_path / "take", tmp_path / "out"
    assert main(["synth", "--mesh", "walk_female_shirt", "--out", str(take), "--cameras", "4",
                 "--size", "320x240", "--frames", "4", "--quiet"]) == 0  # fmt: skip
    meta = json.loads((take / "take.json").read_text())
    assert meta["body"]["source"] == "walk_female_shirt.npz" and not (take / "truth_q.csv").exists()
    assert main(["track", str(take), "--init", str(take / "truth.trc"), "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["eval", str(out), "--truth", str(take / "truth.trc"), "--no-plots"]) == 0
    text = capsys.readouterr().out
    mpjpe = float(text.split("MPJPE")[1].split()[0])
    free = float(text.split("offset-free MPJPE")[1].split()[0])
    floor = float(text.split("floor (IK on truth)")[1].split()[0])
    assert np.isfinite([mpjpe, free, floor]).all()
    assert mpjpe < 45.0 and free <= mpjpe and floor < mpjpe
