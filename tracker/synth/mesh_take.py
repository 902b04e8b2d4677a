"""A synthetic take of a realistic body: a mesh motion rendered into a rig (``tracker synth
--mesh``), with the mesh skeleton's joints as the truth.

The scene is the cones' (``tracker.synth.scene``: the room, clutter, illumination drift, sensor
noise, empty-scene frames for background subtraction), without the floor shadow (the scene casts
it from cones). truth.trc holds the mesh's own joint centres; there is no truth_q.csv (the body
is not ours, so no configuration of ours is its truth).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from tracker.errors import OptionError
from tracker.synth.clip import synth_rig, warn_few_views
from tracker.synth.mesh import MESH_SUPERSAMPLE, MeshMotion, load_mesh_motion, render_mesh
from tracker.synth.scene import SynthOptions
from tracker.synth.writer import write_rendered_take
from tracker.util.progress import FrameProgress

#: The mesh motions shipped in ``tracker/data/meshes`` (anny bodies; see its README.md).
SHIPPED_MESHES = ("walk_female_shirt", "kick_tall_thin")


def shipped_mesh(name) -> Path:
    """The path of a mesh motion: a file path as given, else a shipped mesh's name (with or
    without ``.npz``)."""
    path = Path(name)
    if path.is_file():
        return path
    stem = path.name[:-4] if path.name.endswith(".npz") else path.name
    if stem in SHIPPED_MESHES:
        return Path(str(resources.files("tracker").joinpath("data", "meshes", f"{stem}.npz")))
    raise OptionError("--mesh", f"a .npz mesh motion or one of {', '.join(SHIPPED_MESHES)}", str(name))


def centred_mesh(mesh: MeshMotion) -> MeshMotion:
    """The motion moved horizontally so that its mean pelvis ("Hip", else the joints' mean) is
    at x = y = 0, where the camera rings aim."""
    hip = mesh.truth[:, mesh.markers.index("Hip")] if "Hip" in mesh.markers else mesh.truth.mean(axis=1)
    offset = hip.mean(axis=0)
    offset[2] = 0.0
    return MeshMotion((mesh.verts - offset).astype(np.float32), mesh.faces, mesh.face_rgb,
                      mesh.truth - offset, mesh.markers, mesh.rate, mesh.meta)  # fmt: skip


def synthesise_mesh_take(
    mesh,
    out_dir,
    *,
    cameras: int = 6,
    size: tuple[int, int] = (640, 480),
    rig_path=None,
    frames: int | None = None,
    seed: int = 0,
    noise: float = 3.0,
    clutter: int = 0,
    supersample: int = MESH_SUPERSAMPLE,
    progress: bool = False,
) -> dict:
    """Write a synthetic take of a mesh motion; returns a small description of it.

    Args:
        mesh: a ``.npz`` path, a shipped mesh's name (``SHIPPED_MESHES``) or a MeshMotion.
        out_dir: the take folder (overwritten if it is a previous take).
        cameras: ring size when no rig is given.
        size: image size (width, height) of the ring, pixels.
        rig_path: calibration TOML to use instead of a ring.
        frames: keep the first N frames.
        seed: scene and noise seed.
        noise: sensor noise sigma, grey levels.
        clutter: number of random shapes in the background.
        supersample: samples per pixel along each axis (odd; anti-aliasing).
        progress: draw a progress bar on stderr (when it is a terminal).

    Raises:
        OptionError: fewer than two cameras, a frame count under 1, an unknown mesh.
        FormatError: a malformed mesh file (naming it and the array).
    """
    if frames is not None and not frames >= 1:
        raise OptionError("frames", "an integer >= 1", frames)
    rig = synth_rig(cameras, size, rig_path)
    source = mesh if isinstance(mesh, MeshMotion) else shipped_mesh(mesh)
    motion = source if isinstance(source, MeshMotion) else load_mesh_motion(source)
    if frames is not None:
        motion = motion.frames(range(min(int(frames), motion.n_frames)))
    motion = centred_mesh(motion)
    few = warn_few_views(rig, motion.truth)

    def render_frame(f: int):
        normals = motion.vertex_normals(f)
        return [(render_mesh(motion, f, cam, supersample=supersample, normals=normals), None) for cam in rig]

    options = SynthOptions(noise_sigma=noise, clutter=clutter, seed=seed, background_frames=5)
    name = "the mesh" if isinstance(source, MeshMotion) else Path(source).name
    write_rendered_take(
        out_dir, rig, motion.n_frames, render_frame, rate=motion.rate, options=options,
        truth_names=motion.markers, truth_points=motion.truth,
        body_meta={"source": name, "mesh": motion.meta, "vertices": int(motion.verts.shape[1]),
                   "triangles": int(len(motion.faces)), "supersample": int(supersample)},
        progress=FrameProgress("synth", bool(progress)), overwrite=True,
    )  # fmt: skip
    return {
        "take": str(out_dir),
        "frames": motion.n_frames,
        "cameras": list(rig.names),
        "rate": motion.rate,
        "mesh": name,
        "height_m": motion.meta.get("height_m"),
        "frames_few_views": int(len(few)),
    }
