"""The articulated body: URDF -> Pinocchio model, cones, keypoints, subject scaling.

The pelvis gets a free-flyer, so the configuration is Pinocchio's ``q`` (nq = 41 for the
default body: x, y, z, quaternion qx, qy, qz, qw, then 34 joint angles) and the tangent
``v`` (nv = 40: linear velocity, angular velocity, 34 joint rates, Pinocchio's LOCAL frame of
the pelvis for the free-flyer part).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from tracker.body.cone import ConeParams, ConeShape
from tracker.body.urdf import UrdfDescription, _rpy_matrix, parse_urdf, read_urdf, scale_urdf, set_landmarks
from tracker.errors import FrameNotFound, ModelError

#: Keypoint names in the OpenPose / Pose2Sim style, in the order of the shared TRC clips.
KEYPOINT_NAMES = (
    "Hip", "RHip", "RKnee", "RAnkle", "RBigToe", "LHip", "LKnee", "LAnkle", "LBigToe",
    "Neck", "Head", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist",
)  # fmt: skip

#: Segments that ``Body.scaled(segments=...)`` knows: name -> (keypoint pair that measures it,
#: links scaled by it, axes of those links that scale). A ``_l`` / ``_r`` suffix selects a side.
SEGMENTS = {
    "thigh": (("{S}Hip", "{S}Knee"), ("thigh_{s}",), "xyz"),
    "shank": (("{S}Knee", "{S}Ankle"), ("shank_{s}",), "xyz"),
    "foot": (("{S}Ankle", "{S}BigToe"), ("foot_{s}",), "xyz"),
    "upper_arm": (("{S}Shoulder", "{S}Elbow"), ("upper_arm_{s}",), "xyz"),
    "forearm": (("{S}Elbow", "{S}Wrist"), ("forearm_{s}", "hand_{s}"), "xyz"),
    "trunk": (("Hip", "Neck"), ("pelvis", "abdomen", "torso"), "xyz"),
    "head": (("Neck", "Head"), ("head",), "xyz"),
    "hip_width": (("RHip", "LHip"), ("pelvis",), "y"),
    "shoulder_width": (("RShoulder", "LShoulder"), ("torso", "clavicle_l", "clavicle_r"), "y"),
}
_SIDED = ("thigh", "shank", "foot", "upper_arm", "forearm")
_SEGMENT_ORDER = ("trunk", "head", "hip_width", "shoulder_width", *_SIDED)


def placements(frames: list) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (N, 3, 3) and translations (N, 3) of N Pinocchio ``SE3`` placements, read as
    one 4x4 ``homogeneous`` each (``.rotation`` and ``.translation`` are a conversion each:
    18 cones take 21 against 89 us); the same values, C-contiguous."""
    H = np.array([M.homogeneous for M in frames]).reshape(-1, 4, 4)
    return np.ascontiguousarray(H[:, :3, :3]), np.ascontiguousarray(H[:, :3, 3])


def default_urdf_path() -> Path:
    """Path of the shipped default body model (``model/humanoid.urdf``).

    Installed, the model ships as the package data ``tracker.model_data``; from a source
    checkout that is not installed, it is the repository's ``model/`` folder.
    """
    try:
        return Path(str(resources.files("tracker.model_data").joinpath("humanoid.urdf")))
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[2] / "model" / "humanoid.urdf"  # tracker/body/ -> the checkout


@dataclass(frozen=True)
class Cone:
    """A body part's cone.

    Attributes:
        name: the link (body part) name, e.g. "thigh_r".
        frame: Pinocchio frame name of the cone frame ("<link>_cone").
        frame_id: Pinocchio frame index.
        shape: the cone's shape parameters (cone frame).
        link2cone: placement of the cone frame in the link frame (``linkMcone``).
    """

    name: str
    frame: str
    frame_id: int
    shape: ConeShape
    link2cone: pin.SE3


class Kinematics(NamedTuple):
    """Everything one forward-kinematics pass gives (see Body.kinematics).

    Attributes:
        R: (C, 3, 3) cone-to-world rotations.
        t: (C, 3) cone frame origins in the world, metres.
        J: (C, 6, nv) cone frame Jacobians, Pinocchio LOCAL_WORLD_ALIGNED (linear rows first:
            the velocity of the cone frame origin, then the angular velocity, world axes), or
            None when not asked for.
    """

    R: np.ndarray
    t: np.ndarray
    J: np.ndarray | None


class Body:
    """The articulated body model.

    Build it with ``Body.from_urdf(path)`` (None: the shipped default). It owns its Pinocchio
    ``model`` and ``data``; methods that take ``q`` run forward kinematics themselves.
    """

    def __init__(self, desc: UrdfDescription):
        self.description = desc
        try:
            model = pin.buildModelFromXML(desc.xml, pin.JointModelFreeFlyer())
        except (RuntimeError, ValueError) as exc:
            raise ModelError(f"{desc.source}: Pinocchio cannot build the model ({exc})") from None
        self.cones: tuple[Cone, ...] = tuple(self._add_cone_frame(model, spec) for spec in desc.cones)
        self.model = model
        self.data = model.createData()
        names = [f.name for f in model.frames]
        missing = [k for k in desc.keypoints if k not in names]
        if missing:
            raise ModelError(f"{desc.source}: keypoint frames missing in the model: {missing}")
        order = [k for k in KEYPOINT_NAMES if k in desc.keypoints]
        order += [k for k in desc.keypoints if k not in KEYPOINT_NAMES]
        self.keypoint_names: tuple[str, ...] = tuple(order)
        self._keypoint_ids = np.array([model.getFrameId(k) for k in order], dtype=int)
        #: (K, 3) metres, in each keypoint's frame: where a 2-D detector's keypoint of that name
        #: lies on this subject (``tracker.track.landmarks``); zero where the URDF places none
        self.landmark_offsets = np.array([desc.landmarks.get(k, (0.0, 0.0, 0.0)) for k in order], float)
        self._has_landmarks = bool(np.any(self.landmark_offsets))
        self._cone_ids = np.array([c.frame_id for c in self.cones], dtype=int)
        #: Pinocchio's frame index of each cone, in ``cones`` order (Python ints)
        self.cone_frame_ids: list[int] = [int(f) for f in self._cone_ids]
        self._keypoint_frames = [int(f) for f in self._keypoint_ids]
        self.cone_params = ConeParams.stack([c.shape for c in self.cones])
        self.joint_names: tuple[str, ...] = tuple(model.names[2:])
        self.lower = np.array(model.lowerPositionLimit, float)
        self.upper = np.array(model.upperPositionLimit, float)
        self.lower[:7], self.upper[:7] = -np.inf, np.inf  # the free-flyer is unbounded

    @staticmethod
    def _add_cone_frame(model: pin.Model, spec) -> Cone:
        if not model.existFrame(spec.link):
            raise ModelError(f"link {spec.link!r} carries a cone but is not a frame of the model")
        link = model.frames[model.getFrameId(spec.link)]
        link2cone = pin.SE3(_rpy_matrix(spec.rpy), np.array(spec.xyz))
        name = f"{spec.link}_cone"
        frame = pin.Frame(name, link.parentJoint, model.getFrameId(spec.link),
                          link.placement * link2cone, pin.FrameType.OP_FRAME)  # fmt: skip
        fid = model.addFrame(frame, False)
        return Cone(spec.link, name, fid, spec.shape, link2cone)

    @classmethod
    def from_urdf(cls, path: str | Path | None = None) -> Body:
        """Load a body from a URDF file (None: the shipped default body)."""
        return cls(read_urdf(default_urdf_path() if path is None else path))

    @classmethod
    def from_xml(cls, xml: str, source: str = "<string>") -> Body:
        """Build a body from URDF text."""
        return cls(parse_urdf(xml, source))

    # --- sizes and configurations -------------------------------------------------------
    @property
    def nq(self) -> int:
        """Size of the configuration q (41 for the default body)."""
        return self.model.nq

    @property
    def nv(self) -> int:
        """Size of the tangent v (40 for the default body)."""
        return self.model.nv

    def frame_id(self, name: str) -> int:
        """Pinocchio frame index of ``name`` (FrameNotFound lists the valid names)."""
        if not self.model.existFrame(name):
            raise FrameNotFound(name, [f.name for f in self.model.frames])
        return self.model.getFrameId(name)

    def neutral(self) -> np.ndarray:
        """The neutral pose, standing on the floor: all angles 0, pelvis raised so the lowest
        cone point is at z = 0 (world Z up). Shape (nq,)."""
        q = pin.neutral(self.model)
        R, t, _ = self.kinematics(q, jacobians=False)
        lowest = np.inf
        for c, Rc, tc in zip(self.cones, R, t, strict=True):
            v, _ = c.shape.mesh(64)
            lowest = min(lowest, float((v @ Rc.T + tc)[:, 2].min()))
        q[2] = -lowest
        return q

    def clip(self, q: np.ndarray) -> np.ndarray:
        """q with its joint angles clipped into the joint limits, quaternion normalised."""
        q = np.array(q, float)
        q[7:] = np.clip(q[7:], self.lower[7:], self.upper[7:])
        q[3:7] /= np.linalg.norm(q[3:7])
        return q

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        """True when every joint angle of q lies within its limits (radians, tolerance tol)."""
        q = np.asarray(q)
        return bool(np.all(q[7:] >= self.lower[7:] - tol) and np.all(q[7:] <= self.upper[7:] + tol))

    def random_configuration(self, rng: np.random.Generator, spread: float = 0.5) -> np.ndarray:
        """A random q: angles uniform in ``spread`` times each joint's range around its middle
        clipped to the limits, random pelvis orientation near upright. Shape (nq,)."""
        q = self.neutral()
        mid = 0.5 * (self.lower[7:] + self.upper[7:])
        half = 0.5 * (self.upper[7:] - self.lower[7:])
        q[7:] = np.clip(mid + spread * half * rng.uniform(-1, 1, half.shape), self.lower[7:], self.upper[7:])
        q[:3] += rng.normal(0, 0.1, 3)
        q[3:7] = pin.Quaternion(pin.exp3(rng.normal(0, 0.3, 3))).coeffs()
        return q

    # --- kinematics ---------------------------------------------------------------------
    def kinematics(self, q: np.ndarray, jacobians: bool = True) -> Kinematics:
        """Cone poses (and Jacobians) at q in one forward-kinematics pass; see Kinematics."""
        m, d = self.model, self.data
        if jacobians:
            pin.computeJointJacobians(m, d, q)
        else:
            pin.forwardKinematics(m, d, q)
        pin.updateFramePlacements(m, d)
        oMf = d.oMf  # one handle: each ``d.oMf`` is a conversion
        R, t = placements([oMf[fid] for fid in self.cone_frame_ids])
        J = None
        if jacobians:
            rf = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            J = np.empty((len(self.cones), 6, m.nv))
            for i, fid in enumerate(self._cone_ids):
                J[i] = pin.getFrameJacobian(m, d, int(fid), rf)
        return Kinematics(R, t, J)

    def cone_poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cone-to-world rotations (C, 3, 3) and cone origins (C, 3) metres, at q."""
        R, t, _ = self.kinematics(q, jacobians=False)
        return R, t

    def cone_jacobians(self, q: np.ndarray) -> np.ndarray:
        """All cone frame Jacobians at q, (C, 6, nv), LOCAL_WORLD_ALIGNED, linear rows first."""
        return self.kinematics(q, jacobians=True).J

    def keypoints(self, q: np.ndarray) -> np.ndarray:
        """3-D keypoints (joint centres) at q, (K, 3) metres, world, in ``keypoint_names`` order."""
        pin.framesForwardKinematics(self.model, self.data, q)
        oMf = self.data.oMf  # one handle: each ``data.oMf`` is a conversion
        return np.array([oMf[f].translation for f in self._keypoint_frames])

    def keypoint_jacobians(self, q: np.ndarray) -> np.ndarray:
        """Jacobians of the keypoints w.r.t. the tangent of q, (K, 3, nv)."""
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        rf = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        return np.stack([pin.getFrameJacobian(m, d, int(f), rf)[:3] for f in self._keypoint_ids])

    def landmarks(self, q: np.ndarray) -> np.ndarray:
        """The detector's landmarks at q, (K, 3) metres, world: each keypoint moved by its
        ``landmark_offsets`` in its frame (the keypoints themselves where the offset is zero)."""
        if not self._has_landmarks:
            return self.keypoints(q)
        pin.framesForwardKinematics(self.model, self.data, q)
        oMf = self.data.oMf  # one handle: each ``data.oMf`` is a conversion
        return np.array(
            [oMf[f].act(o) for f, o in zip(self._keypoint_frames, self.landmark_offsets, strict=True)]
        )

    def landmark_jacobians(self, q: np.ndarray) -> np.ndarray:
        """Jacobians of ``landmarks`` w.r.t. the tangent of q, (K, 3, nv): the keypoint frame's
        LOCAL_WORLD_ALIGNED linear rows minus [R o]x times its angular rows."""
        if not self._has_landmarks:
            return self.keypoint_jacobians(q)
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        rf = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        out = []
        oMf = d.oMf
        for f, o in zip(self._keypoint_frames, self.landmark_offsets, strict=True):
            J = pin.getFrameJacobian(m, d, f, rf)
            r = oMf[f].rotation @ o
            out.append(J[:3] - pin.skew(r) @ J[3:])
        return np.stack(out)

    def with_landmarks(self, offsets: dict[str, np.ndarray]) -> Body:
        """A copy of this body whose URDF places the detector's landmarks at ``offsets``
        (keypoint name -> (3,) metres in the keypoint's frame); this body is untouched."""
        unknown = sorted(set(offsets) - set(self.keypoint_names))
        if unknown:
            raise ModelError(f"with_landmarks: not keypoints of the body: {unknown}")
        return Body.from_xml(set_landmarks(self.description.xml, dict(offsets)), self.description.source)

    def segment_lengths(self) -> dict[str, float]:
        """Lengths of the SEGMENTS (per side where sided) at the neutral pose, metres."""
        kp = dict(zip(self.keypoint_names, self.keypoints(self.neutral()), strict=True))
        return segment_lengths_of(kp)

    # --- subject scaling -----------------------------------------------------------------
    def scaled(self, height: float | None = None, segments: dict[str, float] | None = None) -> Body:
        """A new body scaled to a subject; this body is untouched.

        Args:
            height: stature in metres; scales every segment by height / this body's height.
            segments: segment lengths in metres, keys from SEGMENTS (e.g. "thigh", or
                "thigh_r" for one side); each scales its links so that the segment, measured
                between its keypoints at the neutral pose, gets that length. Applied after
                ``height``.
        """
        scales: dict[str, np.ndarray] = {}
        body = self
        if height is not None:
            if not np.isfinite(height) or height <= 0:
                raise ModelError(f"scaled: height must be a positive number of metres, got {height}")
            factor = height / self.height()
            scales = {c.name: np.full(3, factor) for c in self.cones}
            body = Body.from_xml(scale_urdf(self.description.xml, scales), self.description.source)
        if segments:
            _check_segments(segments)
            # Lengths first, then widths measured on the lengthened body, so both are exact.
            for group in (("trunk", "head", *_SIDED), ("hip_width", "shoulder_width")):
                scales = _segment_scales(segments, body.segment_lengths(), group)
                if scales:
                    body = Body.from_xml(scale_urdf(body.description.xml, scales), body.description.source)
        return body

    def height(self) -> float:
        """Stature at the neutral pose: top of the highest cone above the floor, metres."""
        q = self.neutral()
        R, t, _ = self.kinematics(q, jacobians=False)
        top = -np.inf
        for c, Rc, tc in zip(self.cones, R, t, strict=True):
            v, _ = c.shape.mesh(64)
            top = max(top, float((v @ Rc.T + tc)[:, 2].max()))
        return top

    def summary(self) -> str:
        """A human-readable summary of the body (sizes, parts, keypoints)."""
        lines = [
            f"body: {self.description.source}",
            f"  nq = {self.nq}, nv = {self.nv}, revolute joints = {len(self.joint_names)}, "
            f"cones = {len(self.cones)}, keypoints = {len(self.keypoint_names)}",
            f"  height = {self.height():.3f} m",
            "  cone         a [m]   b [m]   k [1/m]  z1 [m]  z2 [m]",
        ]
        for c in self.cones:
            s = c.shape
            lines.append(f"  {c.name:<12} {s.a:6.3f}  {s.b:6.3f}  {s.k:7.3f}  {s.z1:6.3f}  {s.z2:6.3f}")
        lines.append("  segments: " + ", ".join(f"{k} {v:.3f}" for k, v in self.segment_lengths().items()))
        return "\n".join(lines)


def segment_lengths_of(points: dict[str, np.ndarray]) -> dict[str, float]:
    """Segment lengths (metres) measurable from named 3-D points; segments whose keypoints
    are missing or NaN are left out. Sided segments get "_r" and "_l" entries."""
    out = {}
    for seg in _SEGMENT_ORDER:
        (p, d), _, _ = SEGMENTS[seg]
        sides = (("R", "r"), ("L", "l")) if seg in _SIDED else (("", ""),)
        for S, s in sides:
            a, b = points.get(p.format(S=S)), points.get(d.format(S=S))
            if a is None or b is None or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
                continue
            out[f"{seg}_{s}" if s else seg] = float(np.linalg.norm(np.asarray(a) - np.asarray(b)))
    return out


def _check_segments(segments: dict[str, float]) -> None:
    for key, length in segments.items():
        base, side = (key[:-2], key[-1]) if key[-2:] in ("_l", "_r") else (key, None)
        if base not in SEGMENTS:
            raise ModelError(f"scaled: unknown segment {key!r}; known: {', '.join(SEGMENTS)}")
        if not np.isfinite(length) or length <= 0:
            raise ModelError(f"scaled: segment {key!r} length must be > 0 metres, got {length}")
        if side is not None and base not in _SIDED:
            raise ModelError(f"scaled: segment {base!r} has no sides; use {base!r}")


def _segment_scales(segments: dict[str, float], current: dict[str, float], group) -> dict:
    """Per-link diagonal scales that give ``segments`` their lengths (links of one group are
    disjoint, so each link gets one factor)."""
    scales: dict[str, np.ndarray] = {}
    for seg in group:
        _, links, axes = SEGMENTS[seg]
        sides = ("r", "l") if seg in _SIDED else ("",)
        for s in sides:
            key = f"{seg}_{s}" if s else seg
            length = segments.get(key, segments.get(seg))
            if length is None or key not in current:
                continue
            factor = length / current[key]
            for link in links:
                name = link.format(s=s)
                sc = scales.setdefault(name, np.ones(3))
                for ax in axes:
                    sc["xyz".index(ax)] = factor
    return scales
