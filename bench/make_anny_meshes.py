"""Bake a realistic human test body in motion: an anny mesh posed by IK onto a TRC clip, to .npz.

The output has the format of ``../shared/data/anny/*.npz`` (see ``../shared/data/README.md``):
``verts`` (F, V, 3) float32 metres Z-up, ``faces`` (T, 3) int32, ``face_bgr`` (T, 3) uint8,
``truth`` (F, 17, 3) float64 and ``markers`` (17,) (the mesh skeleton's joint centres under the
motions' marker names), ``rate`` and ``meta`` (a JSON string). Nothing here is needed at test or
run time: the project reads the baked arrays with NumPy only.

How a body is made:
- Shape: anny 0.6.2's default model (rig "anny", topology "anny", the tongue's 448 triangles
  dropped) at the given phenotypes. ``height_m`` and ``mass_kg`` are anny's ``Anthropometry`` of
  the rest mesh (height = z extent, mass = volume x 980 kg/m^3).
- Scale: ``motion_scale`` = the body's leg length (hip -> knee -> ankle, right leg, anny's
  reference pose) / the clip's (RHip -> RKnee -> RAnkle, mean over frames). The clip is scaled by
  it about its mean pelvis ground point (mean Hip x, y over the frames used; z = 0, so the floor
  stays at z = 0). Both are the shipped files' conventions (their motion_scale to 1e-8).
- Pose, frame by frame (L-BFGS, each frame warm-started from the previous one), with the shipped
  files' degrees of freedom (recovered by fitting anny's skinning to their vertices, exact to
  0.003 mm): the root (6), one rotation shared by both pelvis bones, spine05, spine04+03,
  spine02+01, the three neck bones, head, each clavicle, upperarm01, upperleg01 and foot (3 DOF
  each); knees (about the reference pose's world X) and elbows (about the normal of the reference
  pose's arm plane) as 1-DOF hinges with a penalty on hyperextension. Twist bones, shoulder01,
  wrists, toes and fingers stay at anny's reference pose. Cost: squared distances of the joints to
  the scaled clip's markers (weight 1; big toes 0.1, pulling the middle of the toe1-1 and toe2-1
  heads; Neck 0: the clip's neck is between the shoulders, anny's neck01 ~9 cm higher), the head's
  axis (neck01 -> head centre) aligned with the clip's Neck -> Head direction (pulling the head
  centre onto the clip's Head would bow or throw back anny's head; ``--head-ik centre`` does it),
  and small penalties on the rotations (the spine's large, so the trunk stays rigid-ish as in the
  shipped files). The IK's residual to the clip is therefore not small at Neck and Head (~10 cm:
  a definition offset) nor at the hips of wide bodies: ``meta.ik_residual_mm``.
- Truth: Hip = the middle of the two ``upperleg01`` heads; RHip / LHip = ``upperleg01`` heads,
  knees = ``lowerleg01``, ankles = ``foot``, Neck = ``neck01``, shoulders = ``upperarm01``,
  elbows = ``lowerarm01``, wrists = ``wrist``; Head = the centre of the rest-pose bounding box of
  the vertices skinned >= 0.8 to the head bone, carried by that bone; big toes = the mean of the
  rest-pose big-toe vertices within 2 mm of its tip, carried by ``toe1-2``. The shipped files'
  convention: bone heads exactly; Head and toes within ~1 mm of theirs on their own poses.
  ``--check REF.npz`` prints the per-joint distance to a reference file's truth (the shipped walk
  reproduces to 1-3 mm at the bone-head joints, ~4 mm Head, ~6 mm Neck, ~10 mm big toes).
- Colours (anny has no clothing assets): per triangle, from its rest-pose centroid and skinning
  weights, with anny's body-part segmentation (eyes, head, hands, feet). Skin everywhere; a short
  hair cap on the skull; eyes grey-white; a T-shirt (torso from the waist, 30% of the way from
  ``spine04`` to ``spine03``, up to 22 mm under ``neck01``, and sleeves to 47% of the upper arm);
  shorts (waist to 45% of the thigh) or trousers (to 88% of the shank); or a swimsuit top (a
  band over the chest). On the shipped female the rule gives the same colour as the file on 98.5%
  of the triangles (shirt 97.8%, shorts 93.3%, hair 83%; ``--check``).
- Floor: ``--floor median`` (default) shifts the whole clip vertically, once, so that the median
  over frames of the lowest vertex is at z = 0 (IK on joint centres leaves the soles 2-6 cm under
  the floor); ``--floor none`` keeps the IK's heights, as the shipped files do (their lowest vertex
  is at z = -0.02 to -0.04 m). The shift is in ``meta.floor_shift_m`` and applies to the truth too.
- Cost: ~0.6 s of one core per frame for the IK (torch on 1 thread), plus ~5 s to load the model;
  a 39-frame walk takes ~30 s, the 98-frame dance_a ~60 s.

Install (a separate venv: neither torch nor anny is a dependency of the package or of CI; torch
2.13.0 CPU is on this machine's disk for Python 3.11, plain ``pip install torch`` would download
GBs of CUDA wheels):

    python -m venv /tmp/anny_venv
    /tmp/anny_venv/bin/pip install torch==2.13.0 numpy scipy
    /tmp/anny_venv/bin/pip install torch==2.13.0 anny==0.6.2
    /tmp/anny_venv/bin/pip install matplotlib        # only for --preview

Run (from the repository; the first run builds anny's model cache in ~/.cache/anny, ~4 min):

    /tmp/anny_venv/bin/python bench/make_anny_meshes.py --shape heavy-male --motion walk \
        --out bench_out/anny/heavy_male_clothed_walk.npz --preview bench_out/anny/heavy_male.png
    /tmp/anny_venv/bin/python bench/make_anny_meshes.py --shape female --motion walk --floor none \
        --out bench_out/anny/repro_walk_female_shirt.npz \
        --check ../shared/data/anny/walk_female_shirt.npz
    # the shipped kick used the clip's first 40 frames: add --frames 40 to reproduce it

``--shape`` takes a preset (``--list-shapes``); ``--phenotype NAME=VALUE`` overrides one
(gender, age, muscle, weight, height, proportions in [0, 1]; age 0.33 child, 0.67 young adult, 1
old), and ``--top``, ``--bottoms``, ``--skin``, ``--hair`` override the clothing. ``--motion`` is
a TRC path or a clip name looked up in ``../shared/data/motions`` and ``tracker/data``.

Origin of what it writes: anny 0.6.2 (NAVER; code Apache-2.0, MakeHuman/MPFB2 assets CC0).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
MOTION_DIRS = [REPO.parent / "shared" / "data" / "motions", REPO / "tracker" / "data"]
ANNY_VERSION = "0.6.2"

MARKERS = (
    "Hip", "RHip", "RKnee", "RAnkle", "RBigToe", "LHip", "LKnee", "LAnkle", "LBigToe",
    "Neck", "Head", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist",
)  # fmt: skip
# Joint -> anny bone whose head it is (Hip, Head and the big toes are handled apart).
JOINT_BONE = {
    "RHip": "upperleg01.R", "RKnee": "lowerleg01.R", "RAnkle": "foot.R",
    "LHip": "upperleg01.L", "LKnee": "lowerleg01.L", "LAnkle": "foot.L",
    "Neck": "neck01", "RShoulder": "upperarm01.R", "RElbow": "lowerarm01.R", "RWrist": "wrist.R",
    "LShoulder": "upperarm01.L", "LElbow": "lowerarm01.L", "LWrist": "wrist.L",
}  # fmt: skip

# Colours, BGR. The first five are the shipped files'.
COLOURS = {
    "hair": (22, 32, 48), "eyes": (205, 205, 215), "shirt": (60, 62, 170), "shorts": (92, 52, 38),
    "skin-light": (150, 180, 228), "skin-medium": (112, 148, 200), "skin-tan": (88, 128, 180),
    "skin-dark": (48, 72, 112), "green": (70, 120, 60), "grey": (85, 85, 85),
    "khaki": (110, 150, 160), "teal": (140, 120, 30), "black": (35, 35, 35),
}  # fmt: skip

PRESETS = {
    # The shipped bodies, to reproduce them.
    "female": dict(
        phenotypes=dict(gender=1.0, age=0.72, muscle=0.45, weight=0.55, height=0.5, proportions=0.5),
        top="shirt",
        bottoms="shorts",
        skin="light",
        hair="short",
    ),
    "tall-thin": dict(
        phenotypes=dict(gender=0.0, age=0.7, muscle=0.3, weight=0.0, height=0.56, proportions=0.5),
        top="none",
        bottoms="shorts",
        skin="medium",
        hair="short",
    ),
    # New ones.
    "heavy-male": dict(
        phenotypes=dict(gender=0.0, age=0.7, muscle=0.25, weight=1.0, height=0.3, proportions=0.5),
        top="shirt",
        bottoms="trousers",
        skin="tan",
        hair="short",
        top_colour="green",
        bottoms_colour="grey",
    ),
    "slim-female": dict(
        phenotypes=dict(gender=1.0, age=0.62, muscle=0.45, weight=0.3, height=0.45, proportions=0.5),
        top="swimsuit",
        bottoms="shorts",
        skin="dark",
        hair="short",
        top_colour="teal",
        bottoms_colour="teal",
    ),
    "older-male": dict(
        phenotypes=dict(gender=0.0, age=1.0, muscle=0.3, weight=0.8, height=0.3, proportions=0.5),
        top="shirt",
        bottoms="trousers",
        skin="light",
        hair="none",
        top_colour="khaki",
        bottoms_colour="black",
    ),
    "child": dict(
        phenotypes=dict(gender=0.5, age=0.36, muscle=0.5, weight=0.5, height=0.5, proportions=0.5),
        top="shirt",
        bottoms="shorts",
        skin="medium",
        hair="short",
    ),
    # The training bodies of the default body's placements (bench/bench_placement.py; none is a
    # benchmark body): train-1, -3, -5 run (all 25 frames), train-2, -4 the first 40 frames of dance_a.
    "train-1": dict(
        phenotypes=dict(gender=0.0, age=0.67, muscle=0.6, weight=0.5, height=0.6, proportions=0.5),
        top="none", bottoms="shorts", skin="medium", hair="short",
    ),
    "train-2": dict(
        phenotypes=dict(gender=1.0, age=0.8, muscle=0.3, weight=0.8, height=0.35, proportions=0.5),
        top="shirt", bottoms="trousers", skin="dark", hair="short",
    ),
    "train-3": dict(
        phenotypes=dict(gender=0.5, age=0.67, muscle=0.5, weight=0.6, height=0.5, proportions=0.5),
        top="shirt", bottoms="shorts", skin="tan", hair="short",
    ),
    "train-4": dict(
        phenotypes=dict(gender=0.0, age=0.9, muscle=0.4, weight=0.8, height=0.45, proportions=0.5),
        top="shirt", bottoms="trousers", skin="light", hair="short",
    ),
    "train-5": dict(
        phenotypes=dict(gender=1.0, age=0.67, muscle=0.6, weight=0.4, height=0.65, proportions=0.5),
        top="swimsuit", bottoms="shorts", skin="medium", hair="short",
    ),
}


# ----------------------------------------------------------------------------------------- input
def read_trc(path: Path) -> tuple[list[str], np.ndarray, float]:
    """Markers of a TRC file.

    Returns:
        names: the marker names; X: (F, M, 3) metres (the file's units must be m); rate: Hz.
    """
    lines = path.read_text().splitlines()
    rate = float(lines[2].split("\t")[0])
    units = lines[2].split("\t")[4].strip()
    if units != "m":
        raise ValueError(f"{path}: units {units!r}, expected 'm'")
    names = [n for n in lines[3].split("\t")[2:] if n.strip()]
    rows = [r.split("\t") for r in lines[5:] if r.strip()]
    X = np.array([[float(v) for v in r[2 : 2 + 3 * len(names)]] for r in rows])
    return names, X.reshape(len(rows), len(names), 3), rate


def find_motion(motion: str) -> Path:
    p = Path(motion)
    if p.is_file():
        return p
    name = p.name if p.suffix == ".trc" else p.name + ".trc"
    for d in MOTION_DIRS:
        if (d / name).is_file():
            return d / name
    raise FileNotFoundError(f"motion {motion!r}: no such file, nor {name} in {[str(d) for d in MOTION_DIRS]}")


# ----------------------------------------------------------------------------------------- model
class AnnyBody:
    """An anny body at fixed phenotypes: rest mesh, skeleton, skinning, joint and colour rules."""

    HINGES = ("lowerleg01.L", "lowerleg01.R", "lowerarm01.L", "lowerarm01.R")
    # 3-DOF groups: name -> (bones sharing one rotation, regularisation weight x REG_BASE in m^2
    # per rad^2). The grouping is the shipped files' (recovered by fitting their vertices): one
    # rotation for both pelvis bones, spine04+03, spine02+01 and the three neck bones.
    GROUPS = {
        "pelvis": (("pelvis.L", "pelvis.R"), 1.0), "spine05": (("spine05",), 100.0),
        "spine_low": (("spine04", "spine03"), 100.0), "spine_high": (("spine02", "spine01"), 100.0),
        "neck": (("neck01", "neck02", "neck03"), 0.1), "head": (("head",), 0.1),
        "clavicle.L": (("clavicle.L",), 3.0), "clavicle.R": (("clavicle.R",), 3.0),
        "upperarm01.L": (("upperarm01.L",), 0.05), "upperarm01.R": (("upperarm01.R",), 0.05),
        "upperleg01.L": (("upperleg01.L",), 0.05), "upperleg01.R": (("upperleg01.R",), 0.05),
        "foot.L": (("foot.L",), 0.2), "foot.R": (("foot.R",), 0.2),
    }  # fmt: skip
    REG_BASE = 1e-4
    # The IK's points and weights (the truth is always the JOINT_BONE / surface convention), as
    # near as found to the shipped files' IK: the clip's Neck (between the shoulders, where anny
    # has no joint: neck01 is ~9 cm higher) is not a target, nor the clip's Head as a point (anny's
    # head would have to bow or throw back to reach it); instead the head's axis (neck01 -> head
    # centre) is aligned with the clip's Neck -> Head direction. The big toes pull the middle of
    # the toe1-1 and toe2-1 heads (the ball of the foot), lightly.
    JOINT_WEIGHTS = {**dict.fromkeys(MARKERS, 1.0), "Neck": 0.0, "Head": 0.0, "RBigToe": 0.1, "LBigToe": 0.1}
    HEAD_DIRECTION_WEIGHT = 1.0  # x (neck01 -> head centre length)^2, on the unit vectors' difference
    IK_POINTS: dict = {
        "RBigToe": ("mid", "toe1-1.R", "toe2-1.R"),
        "LBigToe": ("mid", "toe1-1.L", "toe2-1.L"),
    }

    def __init__(self, phenotypes: dict[str, float]):
        import anny
        import torch

        self.torch = torch
        self.model = m = anny.Anny()  # rig "anny", topology "anny", pose parameterization local-ref
        self.labels = list(m.bone_labels)
        self.phenotypes = {k: float(v) for k, v in phenotypes.items()}
        pose, pheno, local, facial = m.get_tensor_inputs(None, self.phenotypes, None, None)
        coeffs = m._get_phenotype_blendshape_coefficients(pheno, local, facial)
        rest = m.get_rest_model(coeffs)
        self.rest_vertices = rest["rest_vertices"]  # (1, V, 3)
        self.rest_bone_poses = rest["rest_bone_poses"]  # (1, B, 4, 4)
        self.rest_heads = rest["rest_bone_heads"][0].detach().numpy()  # (B, 3)
        rv = self.rest_vertices[0].detach().numpy()
        self.rv = rv
        faces = m.faces.detach().numpy().astype(np.int64)
        from anny.face_segmentation import get_face_segmentation_mask

        self.seg = {
            lab: get_face_segmentation_mask(m, [lab]).numpy()
            for lab in ("body", "head", "tongue", "eye_back.L", "eye_front.L", "eye_back.R", "eye_front.R")
        }
        keep = ~self.seg["tongue"]  # the shipped files drop the tongue
        self.faces = faces[keep]
        self.seg = {k: v[keep] for k, v in self.seg.items()}
        B = len(self.labels)
        w = m.vertex_bone_weights.detach().numpy()
        idx = m.vertex_bone_indices.detach().numpy()
        self.W = np.zeros((len(rv), B))
        np.add.at(self.W, (np.repeat(np.arange(len(rv)), idx.shape[1]), idx.ravel()), w.ravel())

        # anny's Anthropometry: height = z extent of the rest mesh, mass = its volume x 980 kg/m^3
        # (all of anny's triangles, as Anthropometry(model) counts them).
        tri = rv[faces]
        self.height_m = float(rv[:, 2].max() - rv[:, 2].min())
        self.mass_kg = float(abs((np.cross(tri[:, 0], tri[:, 1]) * tri[:, 2]).sum() / 6.0) * 980.0)

        # The reference pose (identity deltas): the pose the IK starts from and the hinge axes.
        eye = torch.eye(4, dtype=m.dtype)[None, None].repeat(1, B, 1, 1)
        _, ref_poses = m.get_bone_transforms(eye, self.rest_bone_poses)
        self.ref_heads = ref_poses[0, :, :3, 3].detach().numpy()
        bi = self.bone_index
        self.axes, self.ref_bend = {}, {}
        for side in "LR":
            # Knee: flexion about the world X axis of the reference pose (the heel moves back).
            # Elbow: about the normal of the reference pose's arm plane (anny's reference pose
            # already bends the elbow about 40 degrees); both as the shipped files have them.
            for hinge, a, b, c in (
                (f"lowerleg01.{side}", f"upperleg01.{side}", f"lowerleg01.{side}", f"foot.{side}"),
                (f"lowerarm01.{side}", f"upperarm01.{side}", f"lowerarm01.{side}", f"wrist.{side}"),
            ):
                u = self.ref_heads[bi(b)] - self.ref_heads[bi(a)]
                v = self.ref_heads[bi(c)] - self.ref_heads[bi(b)]
                axis = np.array([1.0, 0.0, 0.0]) if hinge.startswith("lowerleg") else np.cross(u, v)
                self.axes[hinge] = axis / np.linalg.norm(axis)
                cos = u @ v / np.linalg.norm(u) / np.linalg.norm(v)
                self.ref_bend[hinge] = float(np.arccos(np.clip(cos, -1, 1)))  # radians, >= 0

        # Surface joints, as rest-pose points carried by one bone.
        head_v = np.where(self.W[:, bi("head")] >= 0.8)[0]
        self.head_point = (rv[head_v].min(0) + rv[head_v].max(0)) / 2
        self.toe_points = {}
        for side in "LR":
            v = np.where(self.W[:, bi(f"toe1-2.{side}")] >= 0.5)[0]
            tip = v[rv[v, 1] < rv[v, 1].min() + 0.002]
            self.toe_points[side] = rv[tip].mean(0)

    def bone_index(self, label: str) -> int:
        return self.labels.index(label)

    # ------------------------------------------------------------------------------------ kinematics
    def leg_length(self) -> float:
        h = self.ref_heads
        bi = self.bone_index
        return float(
            np.linalg.norm(h[bi("upperleg01.R")] - h[bi("lowerleg01.R")])
            + np.linalg.norm(h[bi("lowerleg01.R")] - h[bi("foot.R")])
        )

    def forward(self, params: dict):
        """Bone transforms (rest -> posed) and poses for a batch of pose parameters.

        Args:
            params: ``root_rotvec`` (N, 3), ``root_t`` (N, 3), ``rotvec`` (N, len(GROUPS), 3) radians,
                ``hinge`` (N, len(HINGES)) radians; torch tensors.
        Returns:
            transforms, poses: (N, B, 4, 4).
        """
        torch = self.torch
        import roma

        n = params["root_t"].shape[0]
        B = len(self.labels)
        dt = params["root_t"].dtype
        axes = torch.as_tensor(np.stack([self.axes[b] for b in self.HINGES]), dtype=dt)
        rv = torch.cat(
            [params["root_rotvec"][:, None], params["rotvec"], params["hinge"][..., None] * axes[None]], 1
        )
        Rg = roma.rotvec_to_rotmat(rv)  # (n, 1 + groups + hinges, 3, 3)
        gather = torch.zeros(B, dtype=torch.long)  # bone -> row of Rg (the last row: identity)
        gather[:] = rv.shape[1]
        gather[0] = 0
        for g, (bones, _) in enumerate(self.GROUPS.values()):
            for b in bones:
                gather[self.bone_index(b)] = 1 + g
        for h, b in enumerate(self.HINGES):
            gather[self.bone_index(b)] = 1 + len(self.GROUPS) + h
        R = torch.cat([Rg, torch.eye(3, dtype=dt).expand(n, 1, 3, 3)], 1)[:, gather]
        D = torch.zeros(n, B, 4, 4, dtype=R.dtype)
        D[..., :3, :3] = R
        D[..., 3, 3] = 1.0
        D[:, 0, :3, 3] = params["root_t"]
        return self.model.get_bone_transforms(D, self.rest_bone_poses.expand(n, -1, -1, -1))

    def joints(self, transforms, poses, ik_points=None):
        """(N, 17, 3) joint centres in MARKERS order, torch, from forward()'s outputs."""
        torch = self.torch
        heads = poses[..., :3, 3]
        bi = self.bone_index
        out = {j: heads[:, bi(b)] for j, b in JOINT_BONE.items()}
        out["Hip"] = (out["RHip"] + out["LHip"]) / 2

        def carried(bone, p):
            T = transforms[:, bi(bone)]
            p = torch.as_tensor(p, dtype=T.dtype)
            return (T[:, :3, :3] @ p) + T[:, :3, 3]

        out["Head"] = carried("head", self.head_point)
        out["RBigToe"] = carried("toe1-2.R", self.toe_points["R"])
        out["LBigToe"] = carried("toe1-2.L", self.toe_points["L"])
        for j, spec in (ik_points or {}).items():  # other points for the IK's targets
            if spec[0] == "head":
                out[j] = heads[:, bi(spec[1])]
            elif spec[0] == "mid":
                out[j] = (heads[:, bi(spec[1])] + heads[:, bi(spec[2])]) / 2
            elif spec[0] == "carried":
                out[j] = carried(spec[1], spec[2])
        return torch.stack([out[j] for j in MARKERS], 1)

    def skin(self, transforms) -> np.ndarray:
        """(N, V, 3) float32 posed vertices (anny's linear blend skinning)."""
        n = transforms.shape[0]
        v = self.model.get_skinned_vertices(self.rest_vertices.expand(n, -1, -1), transforms)
        return v.detach().numpy().astype(np.float32)

    # ------------------------------------------------------------------------------------ colours
    def face_colours(
        self, top: str, bottoms: str, skin: str, hair: str, top_colour: str, bottoms_colour: str
    ):
        """(T, 3) uint8 BGR per triangle, and the count of triangles per class."""
        rv, W, S, bi, H = self.rv, self.W, self.faces, self.bone_index, self.rest_heads
        c = rv[S].mean(1)  # rest-pose centroids
        Wf = W[S].mean(1)  # face-mean skinning weights
        body = self.seg["body"]
        eyes = (
            self.seg["eye_back.L"]
            | self.seg["eye_front.L"]
            | self.seg["eye_back.R"]
            | self.seg["eye_front.R"]
        )
        arm_bones = [
            b
            for b in self.labels
            if b.split(".")[0].startswith(
                ("shoulder", "upperarm", "lowerarm", "wrist", "finger", "metacarpal")
            )
        ]
        arm = Wf[:, [bi(b) for b in arm_bones]].sum(1) >= 0.5
        side = np.where(c[:, 0] >= 0, "L", "R")

        def along(a, b):  # fraction of the way from bone a's head to bone b's head, per side
            t = np.empty(len(c))
            for s in "LR":
                p, q = H[bi(f"{a}.{s}")], H[bi(f"{b}.{s}")]
                m = side == s
                t[m] = (c[m] - p) @ (q - p) / ((q - p) @ (q - p))
            return t

        z = c[:, 2]
        z_waist = H[bi("spine04"), 2] + 0.3 * (H[bi("spine03"), 2] - H[bi("spine04"), 2])
        z_neck = H[bi("neck01"), 2] - 0.022
        t_thigh = along("upperleg01", "lowerleg01")
        t_shank = along("lowerleg01", "foot")
        t_upperarm = along("upperarm01", "lowerarm01")
        leg = (
            Wf[:, [bi(b) for b in self.labels if b.startswith(("upperleg", "lowerleg", "foot", "toe"))]].sum(
                1
            )
            >= 0.5
        )

        labels = np.full(len(S), "skin", dtype=object)
        if hair == "short":
            labels[self.hair_mask(c, Wf)] = "hair"
        labels[eyes] = "eyes"
        if top == "shirt":
            labels[body & (z >= z_waist) & ((~arm & (z < z_neck)) | (arm & (t_upperarm < 0.47)))] = "top"
        elif top == "swimsuit":
            z_lo = H[bi("spine02"), 2] + 0.25 * (H[bi("spine01"), 2] - H[bi("spine02"), 2])
            z_hi = H[bi("spine01"), 2] + 0.45 * (H[bi("neck01"), 2] - H[bi("spine01"), 2])
            labels[body & ~arm & (z >= z_lo) & (z < z_hi)] = "top"
        if bottoms in ("shorts", "trousers"):
            below = body & ~arm & (z < z_waist)
            cut = (t_thigh < 0.45) if bottoms == "shorts" else ((t_thigh < 1.0) | (t_shank < 0.88))
            labels[below & (~leg | cut)] = "bottoms"
        palette = {
            "skin": COLOURS[f"skin-{skin}"], "hair": COLOURS["hair"], "eyes": COLOURS["eyes"],
            "top": COLOURS[top_colour], "bottoms": COLOURS[bottoms_colour],
        }  # fmt: skip
        bgr = np.array([palette[lab] for lab in labels], dtype=np.uint8)
        counts = {k: int((labels == k).sum()) for k in palette}
        return bgr, counts

    def hair_mask(self, c: np.ndarray, Wf: np.ndarray) -> np.ndarray:
        """Triangles of a short hair cap: head-bone triangles above a hairline that runs from
        the forehead down behind the ears to the nape (a quadric in head-size units, fitted to the
        shipped files' hair)."""
        bi = self.bone_index
        head_v = np.where(self.W[:, bi("head")] >= 0.8)[0]
        lo, hi = self.rv[head_v].min(0), self.rv[head_v].max(0)
        centre = (lo + hi) / 2
        size = hi[2] - centre[2]
        x, y, z = ((c - centre) / size).T
        score = -2.1 + 6.34 * y + 7.84 * z - 1.29 * x * x + 3.63 * y * y + 3.85 * z * z - 6.16 * y * z
        return (Wf[:, bi("head")] >= 0.8) & self.seg["head"] & (score > -0.3)


# ------------------------------------------------------------------------------------------- IK
def rotation_to_rotvec(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_rotvec()


def kabsch(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R, t minimising |R A + t - B|^2 over rows. A, B: (N, 3)."""
    ca, cb = A.mean(0), B.mean(0)
    U, _, Vt = np.linalg.svd((A - ca).T @ (B - cb))
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ D @ U.T
    return R, cb - R @ ca


def solve_ik(body: AnnyBody, targets: np.ndarray, iters: int = 60, log=print):
    """Per-frame IK of the body's 17 joints onto targets (F, 17, 3) metres.

    Returns:
        transforms (F, B, 4, 4) torch, joints (F, 17, 3) numpy, residual (F, 17) metres.
    """
    torch = body.torch
    dt = body.model.dtype
    nf = len(targets)
    reg = torch.as_tensor([r for _, r in body.GROUPS.values()], dtype=dt) * body.REG_BASE
    i_head, i_neck = MARKERS.index("Head"), MARKERS.index("Neck")
    head_dir = targets[:, i_head] - targets[:, i_neck]
    head_dir = torch.as_tensor(head_dir / np.linalg.norm(head_dir, axis=1, keepdims=True), dtype=dt)
    head_len = float(np.linalg.norm(body.head_point - body.rest_heads[body.bone_index("neck01")]))
    bend = torch.as_tensor([body.ref_bend[h] for h in body.HINGES], dtype=dt)
    wj = torch.as_tensor([body.JOINT_WEIGHTS[j] for j in MARKERS], dtype=dt)
    hinge_reg = 1e-6
    # Frame 0: root placed by the rigid fit of the trunk joints, from the reference pose.
    trunk = [MARKERS.index(j) for j in ("Hip", "RHip", "LHip", "Neck", "RShoulder", "LShoulder")]
    p = {
        "root_rotvec": torch.zeros(1, 3, dtype=dt),
        "root_t": torch.zeros(1, 3, dtype=dt),
        "rotvec": torch.zeros(1, len(body.GROUPS), 3, dtype=dt),
        "hinge": torch.zeros((1, len(body.HINGES)), dtype=dt),
    }
    with torch.no_grad():
        j0 = body.joints(*body.forward(p))[0].numpy()
    R0, t0 = kabsch(j0[trunk], targets[0][trunk])
    p["root_rotvec"][:] = torch.as_tensor(rotation_to_rotvec(R0), dtype=dt)
    p["root_t"][:] = torch.as_tensor(t0, dtype=dt)  # the root sits at the origin in the reference pose

    transforms, joints, residual = [], [], []
    for f in range(nf):
        tgt = torch.as_tensor(targets[f], dtype=dt)
        x = {k: v.detach().clone().requires_grad_(True) for k, v in p.items()}
        prev = {k: v.detach().clone() for k, v in p.items()}
        opt = torch.optim.LBFGS(list(x.values()), lr=1.0, max_iter=iters * (4 if f == 0 else 1),
                                tolerance_grad=1e-10, tolerance_change=1e-14, history_size=50,
                                line_search_fn="strong_wolfe")  # fmt: skip

        def closure(opt=opt, x=x, tgt=tgt, f=f, prev=prev):
            opt.zero_grad()
            T, P = body.forward(x)
            J = body.joints(T, P, body.IK_POINTS)[0]
            e = J - tgt
            loss = (wj[:, None] * e * e).sum()
            if body.HEAD_DIRECTION_WEIGHT:  # the head's axis along the clip's Neck -> Head
                Jt = body.joints(T, P)[0]
                u = Jt[i_head] - Jt[i_neck]
                du = u / u.norm() - head_dir[f]
                loss = loss + body.HEAD_DIRECTION_WEIGHT * head_len**2 * (du * du).sum()
            loss = loss + (reg[:, None] * x["rotvec"][0] ** 2).sum() + hinge_reg * (x["hinge"] ** 2).sum()
            loss = loss + 1e-2 * torch.relu(-(x["hinge"] + bend)).pow(2).sum()  # no hyperextension
            if f > 0:  # a little temporal smoothness, against flips of the free twists
                loss = loss + 1e-6 * ((x["rotvec"] - prev["rotvec"]) ** 2).sum()
            loss.backward()
            return loss

        opt.step(closure)
        with torch.no_grad():
            p = {k: v.detach() for k, v in x.items()}
            T, P = body.forward(p)
            J = body.joints(T, P)[0].numpy()
        transforms.append(T[0])
        joints.append(J)
        residual.append(np.linalg.norm(J - targets[f], axis=1))
        if f == 0 or (f + 1) % 10 == 0 or f == nf - 1:
            log(f"  frame {f + 1}/{nf}: mean joint residual {1000 * residual[-1].mean():.1f} mm")
    return torch.stack(transforms), np.stack(joints), np.stack(residual)


# ------------------------------------------------------------------------------------- preview
def render_preview(verts: np.ndarray, faces: np.ndarray, bgr: np.ndarray, path: Path, title: str) -> None:
    """Flat-shaded orthographic views (painter's algorithm) of one frame: from -Y, +X, +Y, -X."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    views = (("from -Y", 0), ("from +X", 90), ("from +Y", 180), ("from -X", 270))
    fig, axs = plt.subplots(1, len(views), figsize=(3.2 * len(views), 5.2))
    rgb = bgr[:, ::-1] / 255.0
    centre = verts.mean(0) * [1, 1, 0]
    for ax, (name, az) in zip(axs, views, strict=True):
        a = np.deg2rad(az)
        Rz = np.array([[np.cos(a), np.sin(a), 0], [-np.sin(a), np.cos(a), 0], [0, 0, 1]])
        v = (verts - centre) @ Rz.T
        tri = v[faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
        vis = n[:, 1] < 0
        order = np.argsort(-tri[vis][:, :, 1].mean(1))
        cols = np.clip(rgb[vis] * (0.35 + 0.65 * np.abs(n[vis][:, 1:2])), 0, 1)[order]
        ax.add_collection(
            PolyCollection(tri[vis][order][:, :, [0, 2]], facecolors=cols, edgecolors=cols, linewidths=0.2)
        )
        ax.set_xlim(v[:, 0].min() - 0.1, v[:, 0].max() + 0.1)
        ax.set_ylim(min(-0.05, v[:, 2].min() - 0.03), v[:, 2].max() + 0.05)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_aspect("equal")
        ax.set_title(name, fontsize=8)
        ax.tick_params(labelsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)


# ---------------------------------------------------------------------------------------- check
def check_against(out: dict, ref_path: Path, log=print) -> dict:
    """Per-joint distance of this bake's truth to a reference file's, and colour agreement."""
    ref = np.load(ref_path, allow_pickle=False)
    n = min(len(ref["truth"]), len(out["truth"]))
    d = np.linalg.norm(out["truth"][:n] - ref["truth"][:n], axis=2) * 1000
    log(f"check against {ref_path.name} ({n} frames): truth distance per joint, mm (mean / max)")
    rows = {}
    for j, name in enumerate(MARKERS):
        rows[name] = (float(d[:, j].mean()), float(d[:, j].max()))
        log(f"  {name:10s} {d[:, j].mean():7.1f} {d[:, j].max():7.1f}")
    log(f"  {'all':10s} {d.mean():7.1f} {d.max():7.1f}")
    dv = np.linalg.norm(out["verts"][:n] - ref["verts"][:n], axis=2) * 1000
    log(f"  vertices: mean {dv.mean():.1f} mm, max {dv.max():.1f} mm")
    if np.array_equal(ref["faces"], out["faces"]):
        same = (ref["face_bgr"] == out["face_bgr"]).all(1)
        log(f"  faces identical; face colours agree on {100 * same.mean():.1f}% of the triangles")
        for col in np.unique(ref["face_bgr"], axis=0):
            m = (ref["face_bgr"] == col).all(1)
            log(
                f"    reference colour {tuple(int(c) for c in col)}: {m.sum()} triangles, {100 * same[m].mean():.1f}% same"
            )
    return {"per_joint_mm": rows, "mean_mm": float(d.mean()), "max_mm": float(d.max())}


# ------------------------------------------------------------------------------------------ main
def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shape", default="female", help="a preset (see --list-shapes)")
    ap.add_argument(
        "--phenotype", action="append", default=[], metavar="NAME=VALUE", help="override one phenotype"
    )
    ap.add_argument(
        "--motion", default="walk", help="TRC path, or a clip name (walk, run, kick, punch, dance_a)"
    )
    ap.add_argument("--out", type=Path, help="output .npz (e.g. bench_out/anny/NAME.npz)")
    ap.add_argument("--top", choices=["shirt", "swimsuit", "none"])
    ap.add_argument("--bottoms", choices=["shorts", "trousers", "none"])
    ap.add_argument("--skin", choices=["light", "medium", "tan", "dark"])
    ap.add_argument("--hair", choices=["short", "none"])
    ap.add_argument("--top-colour", choices=sorted(COLOURS))
    ap.add_argument("--bottoms-colour", choices=sorted(COLOURS))
    ap.add_argument(
        "--head-ik",
        choices=["direction", "centre"],
        default="direction",
        help="the head's axis along the clip's Neck -> Head (default, as the shipped files), or its centre onto the clip's Head",
    )
    ap.add_argument("--floor", choices=["median", "none"], default="median")
    ap.add_argument("--frames", type=int, help="only the first N frames (a quick try)")
    ap.add_argument("--iters", type=int, default=60, help="L-BFGS iterations per frame (x4 on the first)")
    ap.add_argument("--preview", type=Path, help="PNG of one frame (needs matplotlib)")
    ap.add_argument("--preview-frame", type=int, help="which frame (default: the middle one)")
    ap.add_argument("--check", type=Path, help="a reference .npz to compare the truth with")
    ap.add_argument("--list-shapes", action="store_true")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.list_shapes:
        for k, v in PRESETS.items():
            print(f"{k:12s} {json.dumps(v)}")
        return 0
    if args.out is None:
        raise SystemExit("--out is required")
    if args.shape not in PRESETS:
        raise SystemExit(f"--shape {args.shape!r}: expected one of {sorted(PRESETS)}")
    spec = dict(PRESETS[args.shape])
    spec["phenotypes"] = dict(spec["phenotypes"])
    for kv in args.phenotype:
        k, _, v = kv.partition("=")
        if k not in spec["phenotypes"]:
            raise SystemExit(f"--phenotype {kv!r}: expected one of {sorted(spec['phenotypes'])}")
        spec["phenotypes"][k] = float(v)
    for k in ("top", "bottoms", "skin", "hair", "top_colour", "bottoms_colour"):
        if getattr(args, k) is not None:
            spec[k] = getattr(args, k)
    spec.setdefault("top_colour", "shirt")
    spec.setdefault("bottoms_colour", "shorts")

    t_start = time.perf_counter()
    motion = find_motion(args.motion)
    names, X, rate = read_trc(motion)
    missing = [m for m in MARKERS if m not in names]
    if missing:
        raise SystemExit(f"{motion}: markers {missing} missing")
    X = X[:, [names.index(m) for m in MARKERS]]
    if args.frames:
        X = X[: args.frames]

    import torch

    torch.set_num_threads(1)  # the machine is shared; one core is enough
    body = AnnyBody(spec["phenotypes"])
    if args.head_ik == "centre":
        body.JOINT_WEIGHTS = {**body.JOINT_WEIGHTS, "Head": 1.0}
        body.HEAD_DIRECTION_WEIGHT = 0.0
    t_model = time.perf_counter()
    I = {m: i for i, m in enumerate(MARKERS)}
    motion_leg = np.mean(
        np.linalg.norm(X[:, I["RHip"]] - X[:, I["RKnee"]], axis=1)
        + np.linalg.norm(X[:, I["RKnee"]] - X[:, I["RAnkle"]], axis=1)
    )
    scale = body.leg_length() / motion_leg
    # Scaled about the clip's mean pelvis ground point, as the shipped files are.
    centre = np.r_[X[:, I["Hip"], :2].mean(0), 0.0]
    print(
        f"{args.shape}: {json.dumps(spec['phenotypes'])}; height {body.height_m:.3f} m, mass {body.mass_kg:.1f} kg; "
        f"{motion.name} {len(X)} frames at {rate:g} Hz, motion_scale {scale:.4f}"
    )
    targets = (X - centre) * scale + centre
    transforms, joints, residual = solve_ik(body, targets, iters=args.iters)
    t_ik = time.perf_counter()
    verts = np.concatenate([body.skin(transforms[i : i + 16]) for i in range(0, len(transforms), 16)])
    shift = 0.0
    if args.floor == "median":
        shift = -float(np.median(verts[:, :, 2].min(1)))
        verts[:, :, 2] += shift
        joints = joints.copy()
        joints[:, :, 2] += shift
    bgr, counts = body.face_colours(
        spec["top"], spec["bottoms"], spec["skin"], spec["hair"], spec["top_colour"], spec["bottoms_colour"]
    )
    t_skin = time.perf_counter()

    meta = {
        "motion_name": motion.stem,
        "start": 0,
        "rate": rate,
        "shape": args.shape,
        "phenotypes": spec["phenotypes"],
        "shirt": spec["top"] == "shirt",
        "top": spec["top"],
        "bottoms": spec["bottoms"],
        "hair": spec["hair"],
        "skin": spec["skin"],
        "motion_scale": float(scale),
        "motion_scale_centre": [round(float(v), 6) for v in centre],
        "floor_shift_m": shift,
        "head_ik": args.head_ik,
        "anny_version": ANNY_VERSION,
        "height_m": round(body.height_m, 3),
        "mass_kg": round(body.mass_kg, 1),
        "ik_residual_mm": {
            "mean": round(1000 * float(residual.mean()), 1),
            "max": round(1000 * float(residual.max()), 1),
        },
        "origin": f"anny {ANNY_VERSION} (NAVER; code Apache-2.0, MakeHuman/MPFB2 assets CC0), posed by IK to "
        f"../motions/{motion.name} scaled by motion_scale (bench/make_anny_meshes.py)",
    }
    out = {
        "verts": verts.astype(np.float32),
        "faces": body.faces.astype(np.int32),
        "face_bgr": bgr,
        "truth": joints.astype(np.float64),
        "markers": np.array(MARKERS),
        "rate": np.float64(rate),
        "meta": json.dumps(meta),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out, **out)
    per_joint = 1000 * residual.mean(0)
    print(
        f"wrote {args.out}: {verts.shape[0]} frames, {verts.shape[1]} vertices, {len(body.faces)} triangles; colours {counts}"
    )
    print(
        "IK residual per joint, mm (mean): "
        + ", ".join(f"{m} {r:.0f}" for m, r in zip(MARKERS, per_joint, strict=True))
    )
    zmin = verts[:, :, 2].min(1)
    print(
        f"lowest vertex z per frame: min {zmin.min():.3f}, median {np.median(zmin):.3f}, max {zmin.max():.3f} m (floor shift {shift:+.3f} m)"
    )
    print(
        f"time: model {t_model - t_start:.1f} s, IK {t_ik - t_model:.1f} s ({1000 * (t_ik - t_model) / len(X):.0f} ms/frame), "
        f"skinning+colours {t_skin - t_ik:.1f} s, total {time.perf_counter() - t_start:.1f} s"
    )
    if args.check:
        check_against(out, args.check)
    if args.preview:
        f = args.preview_frame if args.preview_frame is not None else len(verts) // 2
        render_preview(
            verts[f],
            out["faces"],
            bgr,
            args.preview,
            f"{args.out.name} frame {f}: {args.shape}, {motion.stem}",
        )
        print(f"preview: {args.preview}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
