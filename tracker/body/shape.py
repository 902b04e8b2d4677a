"""The subject's shape as one parameter vector, and the analytic shape Jacobian of contour points.

The vector ``x`` (dimensionless, 1 = the base body) holds, in ``ShapeSpace.names`` order:

- ``<group>.a`` and ``<group>.b``: factors of the cone half-axes ``a``, ``b`` (the radii at
  z = 0, cone frame) of every cone of the group; left and right share a group (``thigh``
  covers ``thigh_r`` and ``thigh_l``).
- ``<segment>.length``: the length scale of a segment of ``tracker.body.SEGMENTS`` (both
  sides): the offsets of the child joints (and keypoints) of its links scale by it along the
  segment's axes, and so do the cone placements and the cones' axial extent ``z1``, ``z2``
  (the taper ``k`` by its inverse, so the radii at the cone's ends are kept). The radii do
  not follow the lengths: they are the ``.a`` / ``.b`` parameters alone.
- ``<group>.taper`` (only with ``ShapeSpace(..., taper=True)``, for the limb groups
  ``TAPER_GROUPS``): the taper ``k`` of the group's cones becomes ``k + (x - 1) / (z2 - z1)``
  (1/metre), i.e. ``x - 1`` is the change of the section's scale ``1 + k z`` over the cone's
  length, a fraction of the radii at z = 0. Off by default: on a few frames the chamfer term
  separates it poorly from ``a`` and ``b``.
- ``<group>.shift_<axis>`` (only with ``ShapeSpace(..., shifts=True)``, the pairs
  ``SHIFT_PARAMS``): the group's cones move in their link frame along the link axis by
  ``(x - 1) * SHIFT_SCALE_M`` metres, the joints staying: where a person's flesh lies about
  the joint centres (a belly ahead of the hips, a heel behind the ankle). Keypoints do not
  move with it.

Bounds (``ShapeSpace.lower`` / ``upper``) come from anthropometry: in ANSUR II (Gordon et al.
2014, US Army, 4082 men and 1986 women), limb and trunk circumferences from the 5th
percentile woman to the 95th percentile man span about -25 % / +35 % of the middle adult
the default body is, and segment lengths about -12 % / +12 % of it (stature 152-187 cm).

Derivatives (``ShapeSpace.point_jacobian``): a contour point ``X(theta, z) =
(a s cos(theta), b s sin(theta), z)``, ``s = 1 + k z`` in its cone's frame, moves with a shape
parameter p by ``R (dX/dp + X_theta dtheta/dp) + dt/dp``, where theta solves
``F cos + G sin + H = 0`` (``F = b c_x``, ``G = a c_y``, ``H = -a b (1 + k c_z)``, c the
camera centre in the cone frame), so ``dtheta/dp = -(F_p cos + G_p sin + H_p) / (G cos - F sin)``.
A length moves every point below the scaled joint offsets rigidly (``dt/dp``, through the
kinematics) and stretches its own cone along z. A shift moves its cones' points rigidly
(``dt/dp = R_link e SHIFT_SCALE_M``) and slides them (the camera centre moves by ``-dt`` in
the cone frame). A taper moves a point (at its fixed z) by
``R (dX/dk + X_theta dtheta/dk) / (z2 - z1)``, ``dX/dk = (a z cos, b z sin, 0)``,
``dtheta/dk = a b c_z / (G cos - F sin)`` (``H_k = -a b c_z``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from tracker.body.body import SEGMENTS, Body
from tracker.body.urdf import CONE_NS, CONE_TAG, _rpy_matrix, scale_urdf
from tracker.errors import ModelError

#: Bounds of the radius factors and the length factors (see the module docstring).
RADIUS_BOUNDS = (0.75, 1.35)
LENGTH_BOUNDS = (0.88, 1.12)
#: Bounds of the taper factors: the section's scale at a cone's far end moves by at most a
#: quarter of the radii at z = 0 (not from anthropometry: a range that keeps every limb cone
#: of the default body a cone, 1 + k z >= 0.38 where its far-end scale is 0.64-0.81).
TAPER_BOUNDS = (0.75, 1.25)
#: Cone groups with a taper parameter (``ShapeSpace(taper=True)``): the long limb cones, whose
#: outline shows the taper over many pixels.
TAPER_GROUPS = ("upper_arm", "forearm", "thigh", "shank")
#: Cone shifts (``ShapeSpace(shifts=True)``): (group, link axis) pairs. The trunk's cones
#: forward (the belly and the buttocks about the hip and spine joints) and the torso's up (the
#: shoulders' height under the torso's outline), the feet forward (the heel about the ankle).
SHIFT_PARAMS = (("pelvis", "x"), ("abdomen", "x"), ("torso", "x"), ("torso", "z"), ("foot", "x"))
#: Metres of cone shift per unit of its factor, and the factor's bounds: +-50 mm (not from
#: anthropometry: a third of the trunk's depth; the heel's length behind the ankle).
SHIFT_SCALE_M = 0.1
SHIFT_BOUNDS = (0.5, 1.5)
#: Cone groups without radius parameters: the clavicle's cone lies inside the torso's, no
#: image sees its outline.
FIXED_GROUPS = ("clavicle",)
#: Segments whose length is a parameter (all of tracker.body.SEGMENTS).
LENGTH_SEGMENTS = ("trunk", "head", "thigh", "shank", "foot", "upper_arm", "forearm", "hip_width",
                   "shoulder_width")  # fmt: skip


def _group(link: str) -> str:
    return link[:-2] if link.endswith(("_r", "_l")) else link


def _segment_links(segment: str) -> tuple[list[str], np.ndarray]:
    """The links a segment scales (both sides) and its axis mask (3,) in their frames."""
    _, links, axes = SEGMENTS[segment]
    names = [link.format(s=s) for link in links for s in ("r", "l")] if "{s}" in links[0] else list(links)
    names = list(dict.fromkeys(names))
    mask = np.array([c in axes for c in "xyz"], float)
    return names, mask


class ShapeSpace:
    """The shape parameters of a base body (``x = ones`` is that body).

    Args:
        base: the body the factors apply to (the default or an IK-scaled body).
        reference: the body the anthropometric bounds are relative to (default: the shipped
            default body); the bounds of ``x`` are those factors divided by the base's own
            factor against the reference, widened to contain 1.
        taper: give the limb groups (``TAPER_GROUPS``) a taper parameter each, after the
            lengths.
        shifts: give the cone shifts of ``SHIFT_PARAMS`` a parameter each, after the tapers.
    """

    def __init__(self, base: Body, reference: Body | None = None, taper: bool = False,
                 shifts: bool = False):  # fmt: skip
        self.base = base
        self.groups = tuple(
            g for g in dict.fromkeys(_group(c.name) for c in base.cones) if g not in FIXED_GROUPS
        )
        self.segments = LENGTH_SEGMENTS
        self.taper_groups = tuple(g for g in TAPER_GROUPS if g in self.groups) if taper else ()
        self.names = (
            tuple(f"{g}.{ax}" for g in self.groups for ax in ("a", "b"))
            + tuple(f"{s}.length" for s in self.segments)
            + tuple(f"{g}.taper" for g in self.taper_groups)
        )
        self.shift_params = tuple((g, ax) for g, ax in SHIFT_PARAMS if g in self.groups) if shifts else ()
        self.names += tuple(f"{g}.shift_{ax}" for g, ax in self.shift_params)
        nr, ns, nt = 2 * len(self.groups), len(self.segments), len(self.taper_groups)
        nh = len(self.shift_params)
        self.n_radii = nr
        #: the lengths' slice of x (the tapers follow it)
        self.lengths = slice(nr, nr + ns)
        bounds = np.array(
            [RADIUS_BOUNDS] * nr + [LENGTH_BOUNDS] * ns + [TAPER_BOUNDS] * nt + [SHIFT_BOUNDS] * nh, float
        )
        self.lower, self.upper = bounds[:, 0].copy(), bounds[:, 1].copy()
        self._rescale_bounds(reference or Body.from_urdf())
        #: per cone, its group's index in ``groups``, -1 for cones without radius parameters
        self.cone_group = np.array(
            [self.groups.index(_group(c.name)) if _group(c.name) in self.groups else -1 for c in base.cones]
        )
        #: per cone, the index in x of its taper parameter, -1 for cones without one
        self.cone_taper = np.array(
            [nr + ns + self.taper_groups.index(_group(c.name)) if _group(c.name) in self.taper_groups else -1
             for c in base.cones]
        )  # fmt: skip
        #: per cone, per link axis, the index in x of its shift parameter, -1 for none
        self.cone_shift = np.full((len(base.cones), 3), -1)
        for p, (g, ax) in enumerate(self.shift_params):
            for i, c in enumerate(base.cones):
                if _group(c.name) == g:
                    self.cone_shift[i, "xyz".index(ax)] = nr + ns + nt + p
        self._seg = [_segment_links(s) for s in self.segments]
        self._base_ab = np.array([[c.shape.a, c.shape.b] for c in base.cones])
        self._cache: tuple[bytes, Body] | None = None

    def _rescale_bounds(self, reference: Body) -> None:
        ref = {c.name: c.shape for c in reference.cones}
        base = {c.name: c.shape for c in self.base.cones}
        ratio = np.ones(self.size)
        for i, g in enumerate(self.groups):
            name = next(c.name for c in self.base.cones if _group(c.name) == g)
            if name in ref:
                ratio[2 * i] = base[name].a / ref[name].a
                ratio[2 * i + 1] = base[name].b / ref[name].b
        seg, seg0 = self.base.segment_lengths(), reference.segment_lengths()
        for p, s in enumerate(self.segments):
            key = s if s in seg else f"{s}_r"
            if key in seg and seg0.get(key):
                ratio[2 * len(self.groups) + p] = seg[key] / seg0[key]
        self.lower = np.minimum(self.lower / ratio, 1.0)
        self.upper = np.maximum(self.upper / ratio, 1.0)

    @property
    def size(self) -> int:
        """Number of shape parameters."""
        return len(self.names)

    def ones(self) -> np.ndarray:
        """The base body's vector, shape (size,)."""
        return np.ones(self.size)

    def clip(self, x: np.ndarray) -> np.ndarray:
        """x clipped into the anthropometric bounds."""
        return np.clip(x, self.lower, self.upper)

    def check(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, float)
        if x.shape != (self.size,) or not np.all(np.isfinite(x)) or np.any(x <= 0):
            raise ModelError(
                f"shape vector: expected ({self.size},) positive finite factors, got shape {x.shape}"
            )
        return x

    # --- the body of a vector ---------------------------------------------------------
    def link_scales(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Per scaled link, its (3,) diagonal scale in the link frame."""
        out: dict[str, np.ndarray] = {}
        for (links, mask), sigma in zip(self._seg, x[self.lengths], strict=True):
            for link in links:
                out[link] = out.get(link, np.ones(3)) * np.where(mask > 0, sigma, 1.0)
        return out

    def body(self, x: np.ndarray) -> Body:
        """The body of the shape vector x (cached for the last x)."""
        x = self.check(x)
        key = x.tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        xml = scale_urdf(self.base.description.xml, self.link_scales(x))
        root = ET.fromstring(xml)
        # every cone keeps its base radii (times its factors): lengths do not scale them
        radii = {c.name: self._base_ab[i] * (x[2 * g : 2 * g + 2] if g >= 0 else 1.0)
                 for i, (c, g) in enumerate(zip(self.base.cones, self.cone_group, strict=True))}  # fmt: skip
        tapers = {c.name: x[j] - 1.0 for c, j in zip(self.base.cones, self.cone_taper, strict=True) if j >= 0}
        shifts = {c.name: self._cone_shift_m(x, i) for i, c in enumerate(self.base.cones)
                  if np.any(self.cone_shift[i] >= 0)}  # fmt: skip
        for link in root.findall("link"):
            cone = link.find(CONE_TAG)
            if cone is not None and link.get("name") in radii:
                a, b = radii[link.get("name")]
                cone.set("a", repr(float(a)))
                cone.set("b", repr(float(b)))
                if link.get("name") in tapers:  # over the (scaled) cone's own length
                    z1, z2, k = (float(cone.get(f)) for f in ("z1", "z2", "k"))
                    cone.set("k", repr(k + float(tapers[link.get("name")]) / (z2 - z1)))
                if link.get("name") in shifts:  # after the lengths scaled the placement
                    xyz = np.array(cone.get("xyz", "0 0 0").split(), float) + shifts[link.get("name")]
                    cone.set("xyz", " ".join(repr(float(v)) for v in xyz))
        ET.register_namespace("tracker", CONE_NS)
        body = Body.from_xml(ET.tostring(root, encoding="unicode"), self.base.description.source)
        self._cache = (key, body)
        return body

    def _cone_shift_m(self, x: np.ndarray, i: int) -> np.ndarray:
        """Cone i's shift (3,), metres in its link frame."""
        js = self.cone_shift[i]
        return np.where(js >= 0, x[js] - 1.0, 0.0) * SHIFT_SCALE_M

    # --- derivatives ------------------------------------------------------------------
    def _link_shifts(self, body: Body, x: np.ndarray) -> list[dict[str, np.ndarray]]:
        """Per length parameter, the world velocity (3,) of every link frame's origin below a
        scaled joint offset, per unit of the parameter (the frames of ``body`` at its last
        forward kinematics)."""
        d = body.data
        joints = body.description.joints
        children: dict[str, list] = {}
        for j in joints:
            children.setdefault(j.parent, []).append(j)
        child_links = {j.child for j in joints}
        roots = [j.parent for j in joints if j.parent not in child_links][:1]
        out = []
        for (links, mask), sigma in zip(self._seg, x[self.lengths], strict=True):
            shifts: dict[str, np.ndarray] = {}
            stack = [(r, np.zeros(3)) for r in roots]
            scaled = set(links)
            while stack:
                link, shift = stack.pop()
                shifts[link] = shift
                for j in children.get(link, ()):
                    s = shift
                    if link in scaled:
                        Mp = d.oMf[body.frame_id(link)]
                        o = Mp.actInv(d.oMf[body.frame_id(j.child)]).translation
                        s = shift + Mp.rotation @ (mask * o) / sigma
                    stack.append((j.child, s))
            out.append(shifts)
        return out

    def point_jacobian(
        self, body: Body, x: np.ndarray, q: np.ndarray, contours, rig, rows=None
    ) -> np.ndarray:
        """d points_world / d x of contour points, (M, 3, size) metres per unit factor.

        Args:
            body: ``self.body(x)``.
            x: (size,) the shape vector.
            q: (nq,) the configuration the contours were computed at.
            contours: ``tracker.contours.extremal_contours(body, q, rig, ...)``.
            rig: the cameras of the contours.
            rows: indices of the contour points wanted (then M = len(rows)); None: all.
        """
        R, t, _ = body.kinematics(q, jacobians=False)
        P = body.cone_params
        sel = slice(None) if rows is None else np.asarray(rows, int)
        cone = contours.cone[sel]
        Rm, tm = R[cone], t[cone]
        centres = np.array([cam.center for cam in rig.cameras])[contours.camera[sel]]
        X = np.einsum("mji,mj->mi", Rm, contours.points_world[sel] - tm)  # cone frame
        c = np.einsum("mji,mj->mi", Rm, centres - tm)
        a, b, k = P.a[cone], P.b[cone], P.k[cone]
        s = 1 + k * X[:, 2]
        th = np.arctan2(X[:, 1] / b, X[:, 0] / a)
        ct, st = np.cos(th), np.sin(th)
        F, G = b * c[:, 0], a * c[:, 1]
        D = G * ct - F * st
        Xth = np.stack([-a * s * st, b * s * ct, np.zeros_like(s)], 1)
        wc = 1 + k * c[:, 2]
        M = len(cone)
        J = np.zeros((M, 3, self.size))
        zero = np.zeros(M)
        # radii: a (F_a = 0, G_a = c_y, H_a = -b (1 + k c_z)) and b
        dth_a = -(c[:, 1] * st - b * wc) / D
        dth_b = -(c[:, 0] * ct - a * wc) / D
        dXa = np.stack([s * ct, zero, zero], 1) + Xth * dth_a[:, None]
        dXb = np.stack([zero, s * st, zero], 1) + Xth * dth_b[:, None]
        g = self.cone_group[cone]
        rows = np.flatnonzero(g >= 0)
        ga = 2 * g[rows]
        J[rows, :, ga] = np.einsum("mij,mj->mi", Rm[rows], dXa[rows]) * (a[rows] / x[ga])[:, None]
        J[rows, :, ga + 1] = np.einsum("mij,mj->mi", Rm[rows], dXb[rows]) * (b[rows] / x[ga + 1])[:, None]
        # lengths: rigid shifts through the kinematics, and the own cone's stretch
        shifts = self._link_shifts(body, x)
        cone_links = [cn.name for cn in body.cones]
        scales = self.link_scales(x)
        specs = {sp.link: sp for sp in body.description.cones}
        for p, ((links, mask), sigma) in enumerate(zip(self._seg, x[self.lengths], strict=True)):
            dt_c = np.array([shifts[p].get(n, np.zeros(3)) for n in cone_links])  # (C, 3)
            alpha = np.zeros(len(cone_links))
            for i, cn in enumerate(body.cones):
                if cn.name in links:
                    Rl = body.data.oMf[body.frame_id(cn.name)].rotation
                    placed = cn.link2cone.translation - self._cone_shift_m(x, i)  # the scaled part
                    dt_c[i] += Rl @ (mask * placed) / sigma
                    col = scales[cn.name] * _rpy_matrix(specs[cn.name].rpy)[:, 2]
                    alpha[i] = float(np.sum(mask * col * col) / (sigma * (col @ col)))
            if not np.any(dt_c) and not np.any(alpha):
                continue
            dt = dt_c[cone]
            al = alpha[cone]
            dc = -np.einsum("mji,mj->mi", Rm, dt)
            dk = -al * k
            dH = -a * b * (dk * c[:, 2] + k * dc[:, 2])
            dth = -(b * dc[:, 0] * ct + a * dc[:, 1] * st + dH) / D
            dX = np.stack([zero, zero, al * X[:, 2]], 1) + Xth * dth[:, None]
            J[:, :, self.n_radii + p] = dt + np.einsum("mij,mj->mi", Rm, dX)
        # tapers: dk/dx = 1 / (z2 - z1); H_k = -a b c_z, F_k = G_k = 0
        jt = self.cone_taper[cone]
        rows = np.flatnonzero(jt >= 0)
        if len(rows):
            z = X[rows, 2]
            dth_k = a[rows] * b[rows] * c[rows, 2] / D[rows]
            dXk = np.stack([a[rows] * z * ct[rows], b[rows] * z * st[rows], zero[rows]], 1)
            dXk += Xth[rows] * dth_k[:, None]
            length = (P.z2 - P.z1)[cone[rows]]
            J[rows, :, jt[rows]] = np.einsum("mij,mj->mi", Rm[rows], dXk) / length[:, None]
        # shifts: the cone moves rigidly by dt = R_link e SHIFT_SCALE_M, its points slide
        for axis in range(3):
            js = self.cone_shift[cone, axis]
            rows = np.flatnonzero(js >= 0)
            if not len(rows):
                continue
            R_link = np.array([body.data.oMf[body.frame_id(cn.name)].rotation for cn in body.cones])
            dt = R_link[cone[rows], :, axis] * SHIFT_SCALE_M
            dc = -np.einsum("mji,mj->mi", Rm[rows], dt)
            dH = -a[rows] * b[rows] * k[rows] * dc[:, 2]
            dth = -(b[rows] * dc[:, 0] * ct[rows] + a[rows] * dc[:, 1] * st[rows] + dH) / D[rows]
            J[rows, :, js[rows]] = dt + np.einsum("mij,mj->mi", Rm[rows], Xth[rows] * dth[:, None])
        return J

    def keypoint_jacobian(self, body: Body, x: np.ndarray, q: np.ndarray) -> np.ndarray:
        """d keypoints / d x, (K, 3, size) metres per unit factor, ``body.keypoint_names`` order
        (radii do not move keypoints)."""
        body.keypoints(q)  # forward kinematics of the frames
        shifts = self._link_shifts(body, x)
        J = np.zeros((len(body.keypoint_names), 3, self.size))
        for p, sh in enumerate(shifts):
            J[:, :, self.n_radii + p] = [sh.get(n, np.zeros(3)) for n in body.keypoint_names]
        return J

    def describe(self, x: np.ndarray, default: Body | None = None) -> dict:
        """What x changes, for run.json: per cone group its radii (metres) and per segment its
        length (metres), beside the default body's."""
        default = default or Body.from_urdf()
        body = self.body(x)
        radii = {}
        dflt = {c.name: c.shape for c in default.cones}
        for c in body.cones:
            g = _group(c.name)
            if g in radii or c.name not in dflt:
                continue
            radii[g] = {
                "a": c.shape.a,
                "b": c.shape.b,
                "default_a": dflt[c.name].a,
                "default_b": dflt[c.name].b,
                **({"k": c.shape.k, "default_k": dflt[c.name].k} if g in self.taper_groups else {}),
            }
        seg, seg0 = body.segment_lengths(), default.segment_lengths()
        lengths = {k: {"length": v, "default": seg0.get(k)} for k, v in seg.items()}
        shifts = {f"{g}.shift_{ax}": round(float(x[self.names.index(f"{g}.shift_{ax}")] - 1.0) * SHIFT_SCALE_M, 4)
                  for g, ax in self.shift_params}  # fmt: skip
        return {
            "factors": dict(zip(self.names, map(float, x), strict=True)),
            "radii_m": radii,
            "lengths_m": lengths,
            **({"shifts_m": shifts} if shifts else {}),
        }
