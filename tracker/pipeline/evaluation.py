"""Accuracy of a tracking run against ground truth (synthetic takes, or mocap).

MPJPE: mean per-joint position error, the mean over frames and keypoints of the 3-D distance
between tracked and true keypoints (matched by name), millimetres. Joint-angle RMS: over the
revolute joints (matched by name) and frames, degrees. Lost frames: MPJPE over 30 mm. A run
keypoint the truth has no marker for is left out, with a warning naming it.

When the truth is not our body's (a mesh's own skeleton, mocap markers), its joints are defined
differently from our URDF's (a knee centre a few centimetres off along the shank, hips inside
the pelvis): two more figures separate that from the tracking error.

- Offset-free MPJPE: each keypoint's mean error over the take, expressed in the keypoint's own
  body frame (it rides with its segment), is removed before the MPJPE: the run's keypoint k at
  frame f becomes ``x_fk + R_fk o_k`` with ``o_k = mean_f R_fk^T (x*_fk - x_fk)``.
- The floor: the MPJPE (and offset-free MPJPE) of our body fitted by IK onto the truth joints at
  every frame (``tracker.ik.fit_sequence``, lengths scaled to the subject): what a tracker of our
  body that saw the truth itself would score.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from tracker.body.body import Body
from tracker.errors import FormatError
from tracker.io.results import Results
from tracker.io.trc import Trc

#: A frame farther than this from the truth (MPJPE, mm) is lost.
LOST_MM = 30.0


@dataclass(frozen=True)
class Evaluation:
    """Errors of a run.

    Attributes:
        frames: number of frames compared.
        mpjpe_mm: mean per-joint position error, mm.
        per_joint_mm: keypoint name -> mean error over frames, mm.
        per_frame_mm: (F,) mean error over keypoints per frame, mm.
        angle_rms_deg: RMS joint-angle error over joints and frames, degrees (None without q truth).
        per_angle_rms_deg: joint name -> RMS error, degrees.
        rms_px: mean RMS chamfer distance of the run, pixels (from frames.csv).
        median_iterations: median solver iterations per frame.
        fps: frames per second of the run (summary.json), None if unknown.
        flagged_frames: frames flagged by the tracker.
        refound_frames: frames where the lost-limb search re-placed a limb (``refound:`` notes).
        disagreement: median silhouette disagreement of the frames (fraction of the observed
            area, frames.csv), None when the run has no such column.
        lost_frames: frames whose MPJPE exceeds ``LOST_MM`` (the README's "lost frames").
        keypoint_lost_frames: frames where at least one keypoint is farther than ``LOST_MM``
            from the truth (a lost hand barely moves a frame's MPJPE).
        unmatched: the run's keypoints without a truth marker of the same name (left out).
        truth_unmatched: the truth's markers that are not keypoints of the run.
        offset_free_mpjpe_mm: MPJPE with each keypoint's mean offset in its body frame removed
            (module docstring), mm; None without the run's body.
        floor_mpjpe_mm: MPJPE of our body fitted by IK onto the truth, mm; None unless asked.
        floor_offset_free_mm: the floor's offset-free MPJPE, mm; None unless asked.
    """

    frames: int
    mpjpe_mm: float
    per_joint_mm: dict[str, float]
    per_frame_mm: np.ndarray
    angle_rms_deg: float | None
    per_angle_rms_deg: dict[str, float]
    rms_px: float
    median_iterations: float
    fps: float | None
    flagged_frames: int
    refound_frames: int = 0
    disagreement: float | None = None
    lost_frames: int = 0
    keypoint_lost_frames: int = 0
    unmatched: tuple[str, ...] = ()
    truth_unmatched: tuple[str, ...] = ()
    offset_free_mpjpe_mm: float | None = None
    floor_mpjpe_mm: float | None = None
    floor_offset_free_mm: float | None = None

    def table(self) -> str:
        """A printable report."""
        lines = [
            f"frames compared      {self.frames}",
            f"MPJPE                {self.mpjpe_mm:.1f} mm",
        ]
        if self.offset_free_mpjpe_mm is not None:
            lines.append(
                f"offset-free MPJPE    {self.offset_free_mpjpe_mm:.1f} mm (each keypoint's mean offset removed)"
            )
        if self.floor_mpjpe_mm is not None:
            lines.append(f"floor (IK on truth)  {self.floor_mpjpe_mm:.1f} mm, offset-free {self.floor_offset_free_mm:.1f} mm "
                         "(our body fitted to the true joints: the joint-definition offset)")  # fmt: skip
        if self.angle_rms_deg is not None:
            lines.append(f"joint-angle RMS      {self.angle_rms_deg:.2f} deg")
        lines += [
            f"RMS chamfer          {self.rms_px:.2f} px (mean over frames)",
            f"iterations / frame   {self.median_iterations:.1f} (median)",
            f"fps                  {self.fps:.1f}" if self.fps else "fps                  n/a",
            f"lost frames          {self.lost_frames} of {self.frames} (MPJPE > {LOST_MM:.0f} mm); "
            f"{self.keypoint_lost_frames} with a keypoint > {LOST_MM:.0f} mm off",
            f"flagged frames       {self.flagged_frames}",
            f"limbs re-found       {self.refound_frames} frames",
        ]
        if self.disagreement is not None:
            lines.append(
                f"silhouettes          {100 * self.disagreement:.2f}% disagreement (median over frames)"
            )
        lines += [
            "per-keypoint error (mm):",
        ]
        for name, v in self.per_joint_mm.items():
            lines.append(f"  {name:<10} {v:7.1f}")
        if self.per_angle_rms_deg:
            worst = sorted(self.per_angle_rms_deg.items(), key=lambda kv: -kv[1])[:5]
            lines.append("worst joint angles (deg RMS): " + ", ".join(f"{k} {v:.1f}" for k, v in worst))
        return "\n".join(lines)


def offset_free_errors(body: Body, qs: np.ndarray, est: np.ndarray, ref: np.ndarray,
                       names: list[str]) -> np.ndarray:  # fmt: skip
    """(F, K) errors, mm, of the keypoints ``est`` (F, K, 3) of ``body`` at ``qs`` (F, nq)
    against ``ref`` (F, K, 3) metres (NaN where missing), each keypoint's mean offset in its own
    body frame removed (module docstring)."""
    import pinocchio as pin

    frames = [body.frame_id(n) for n in names]
    R = np.empty((len(qs), len(names), 3, 3))
    for f, q in enumerate(qs):
        pin.framesForwardKinematics(body.model, body.data, q)
        for k, fid in enumerate(frames):
            R[f, k] = body.data.oMf[fid].rotation
    local = np.einsum("fkji,fkj->fki", R, ref - est)  # R^T (x* - x), in the keypoint's frame
    offset = np.nanmean(local, axis=0)  # (K, 3); a keypoint never seen: NaN, left so
    moved = est + np.einsum("fkij,kj->fki", R, np.nan_to_num(offset))
    return np.linalg.norm(moved - ref, axis=2) * 1e3


def ik_floor(truth: Trc, names: list[str], frames: np.ndarray) -> tuple[float, float]:
    """(MPJPE, offset-free MPJPE), mm, of our default body fitted by IK onto the truth's joints
    at ``frames`` (lengths scaled to the subject), over the keypoints ``names``."""
    from tracker.ik.subject import fit_sequence

    sub = Trc(truth.names, truth.points[frames], truth.times[frames], truth.frame_numbers[frames],
              truth.rate, truth.units)  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        body, qs, _ = fit_sequence(Body.from_urdf(), sub, restart=None)
    est = np.stack([body.keypoints(q) for q in qs])[:, [body.keypoint_names.index(n) for n in names]]
    ref = sub.points[:, [truth.names.index(n) for n in names]]
    raw = np.linalg.norm(est - ref, axis=2) * 1e3
    free = offset_free_errors(body, qs, est, ref, names)
    return float(np.nanmean(raw)), float(np.nanmean(free))


def evaluate_run(
    results: Results,
    truth: Trc,
    truth_q: tuple[np.ndarray, np.ndarray, tuple[str, ...]] | None = None,
    *,
    body: Body | None = None,
    floor: bool = False,
) -> Evaluation:
    """Compare a run with ground truth.

    Args:
        results: the run (read_results).
        truth: true keypoints, Z-up as the run's (a Y-up file: ``read_trc(path, up="auto")``,
            as ``tracker eval --truth`` reads it); frame i of the run is compared with row i.
        truth_q: optional (frames, q (F, nq), names) of the true joint parameters.
        body: the run's body (its body.urdf): adds the offset-free MPJPE.
        floor: also fit our body by IK onto the truth (``ik_floor``; about 1 s per 40 frames).

    Raises:
        FormatError: no keypoint name in common, or the truth has fewer frames than the run.
    """
    names = [n for n in results.keypoint_names if n in truth.names]
    unmatched = tuple(n for n in results.keypoint_names if n not in truth.names)
    truth_unmatched = tuple(n for n in truth.names if n not in results.keypoint_names)
    if names and unmatched:
        warnings.warn(
            f"truth has no marker for keypoint(s) {', '.join(unmatched)}: left out of MPJPE"
            + (f" (truth markers not matched: {', '.join(truth_unmatched)})" if truth_unmatched else ""),
            stacklevel=2,
        )
    if not names:
        raise FormatError(
            f"truth has no keypoint in common with the run: run {results.keypoint_names}, truth {truth.names}"
        )
    frames = results.frames
    if len(frames) and frames.max() >= truth.points.shape[0]:
        raise FormatError(f"truth has {truth.points.shape[0]} frames; the run reaches frame {frames.max()}")
    est = results.keypoints[:, [results.keypoint_names.index(n) for n in names]]
    ref = truth.points[frames][:, [truth.names.index(n) for n in names]]
    err = np.linalg.norm(est - ref, axis=2) * 1e3  # (F, K) mm, NaN where truth is missing
    per_joint = {n: float(np.nanmean(err[:, k])) for k, n in enumerate(names)}
    per_frame = np.nanmean(err, axis=1)
    angle_rms, per_angle = None, {}
    if truth_q is not None:
        t_frames, t_q, t_names = truth_q
        common = [n for n in results.q_names[7:] if n in t_names[7:]]
        row = {f: i for i, f in enumerate(t_frames)}
        keep = [i for i, f in enumerate(frames) if f in row]
        if common and keep:
            a = results.q[keep][:, [results.q_names.index(n) for n in common]]
            b = t_q[[row[frames[i]] for i in keep]][:, [t_names.index(n) for n in common]]
            d = np.degrees(np.angle(np.exp(1j * (a - b))))  # wrapped difference
            angle_rms = float(np.sqrt(np.mean(d**2)))
            per_angle = {n: float(np.sqrt(np.mean(d[:, k] ** 2))) for k, n in enumerate(common)}
    offset_free = None
    if body is not None and len(frames):
        offset_free = float(np.nanmean(offset_free_errors(body, results.q, est, ref, names)))
    floor_mm = floor_free = None
    if floor and len(frames):
        floor_mm, floor_free = ik_floor(truth, names, frames)
    rms = [float(r["rms_px"]) for r in results.diagnostics if r.get("rms_px")]
    its = [float(r["iterations"]) for r in results.diagnostics if r.get("iterations")]
    flagged = sum(1 for r in results.diagnostics if r.get("failed") == "1")
    refound = sum(1 for r in results.diagnostics if "refound:" in str(r.get("flags", "")))
    disagreement = [float(r["disagreement"]) for r in results.diagnostics if r.get("disagreement")]
    return Evaluation(
        frames=len(frames),
        mpjpe_mm=float(np.nanmean(err)),
        per_joint_mm=per_joint,
        per_frame_mm=per_frame,
        angle_rms_deg=angle_rms,
        per_angle_rms_deg=per_angle,
        rms_px=float(np.mean(rms)) if rms else 0.0,
        median_iterations=float(np.median(its)) if its else 0.0,
        fps=results.summary.get("fps"),
        flagged_frames=flagged,
        refound_frames=refound,
        disagreement=float(np.median(disagreement)) if disagreement else None,
        lost_frames=int(np.sum(per_frame > LOST_MM)),
        keypoint_lost_frames=int(np.sum(np.nanmax(np.where(np.isnan(err), -1.0, err), axis=1) > LOST_MM)),
        unmatched=unmatched,
        truth_unmatched=truth_unmatched,
        offset_free_mpjpe_mm=offset_free,
        floor_mpjpe_mm=floor_mm,
        floor_offset_free_mm=floor_free,
    )
