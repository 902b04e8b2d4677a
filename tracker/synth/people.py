"""Synthetic takes of several bodies, each with its own motion, composed by depth.

Every frame's bodies are cast together: their posed cones are concatenated and each pixel's
viewing ray keeps its first hit (``tracker.synth.render.render_cones``), which is a per-pixel
z-buffer between the bodies. The take's masks are the union of the bodies' silhouettes (what the
tracker reads); each person's truth goes to ``people/person_NN/`` (truth.trc with blank cells
where the person is absent, truth_q.csv, truth_body.urdf) and ``people/people.json`` says per
person and frame in how many views the person shows (docs/formats.md, "Synthetic takes of
several people").
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tracker.body.body import Body
from tracker.body.cone import ConeParams
from tracker.camera.rig import Rig
from tracker.io.qcsv import q_names, write_q_csv
from tracker.io.take import Take
from tracker.io.trc import Trc, write_trc
from tracker.synth.raycast import PosedCones, part_colours
from tracker.synth.render import render_cones
from tracker.synth.scene import SynthOptions
from tracker.synth.writer import TRC_DECIMALS, _checked_qs, write_rendered_take
from tracker.util.atomic import write_text_atomic

#: A person "shows" in a view with at least this many unoccluded pixels of its own.
MIN_VIEW_PIXELS = 50
#: Clothes tint per person (RGB factors on the part colours), cycled.
TINTS = ((1.0, 1.0, 1.0), (0.55, 0.85, 1.25), (1.25, 0.8, 0.55), (0.7, 1.2, 0.7))


@dataclass(frozen=True, eq=False)
class SynthPerson:
    """One rendered person of a take.

    Attributes:
        body: the person's (subject-scaled) body.
        qs: (F, nq) configurations, one per frame of the take.
        present: (F,) bool, frames in which the person is in the scene (None: every frame);
            an absent person is not rendered and its truth rows are blank.
    """

    body: Body
    qs: np.ndarray
    present: np.ndarray | None = None


def placed(trc: Trc, x: float, y: float, yaw_deg: float) -> Trc:
    """The clip turned by ``yaw_deg`` about the vertical through its first Hip position and
    moved so that this position is at (x, y) metres (height unchanged)."""
    hip = trc.names.index("Hip") if "Hip" in trc.names else 0
    origin = np.array(trc.points[0, hip], float)
    origin[2] = 0.0
    a = np.deg2rad(yaw_deg)
    R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    points = (trc.points - origin) @ R.T + np.array([x, y, 0.0])
    return Trc(trc.names, points, trc.times, trc.frame_numbers, trc.rate, trc.units)


def _together(posed: list[PosedCones]) -> PosedCones:
    """One PosedCones of several bodies' cones, in order (labels index the concatenation)."""
    params = ConeParams(
        *(np.concatenate([getattr(p.params, f) for p in posed]) for f in ("a", "b", "k", "z1", "z2"))
    )
    return PosedCones(
        np.concatenate([p.R for p in posed]),
        np.concatenate([p.t for p in posed]),
        params,
        np.concatenate([p.colours for p in posed]),
    )


def _checked_people(people: list[SynthPerson]) -> tuple[int, list[np.ndarray]]:
    if not people:
        raise ValueError("people: expected at least one SynthPerson")
    qs = [_checked_qs(p.body, p.qs) for p in people]
    F = len(qs[0])
    present = []
    for i, (p, q) in enumerate(zip(people, qs, strict=True)):
        if len(q) != F:
            raise ValueError(f"people[{i}].qs: {len(q)} frames, people[0] has {F}")
        mask = np.ones(F, bool) if p.present is None else np.asarray(p.present, bool)
        if mask.shape != (F,):
            raise ValueError(f"people[{i}].present: expected shape ({F},), got {mask.shape}")
        present.append(mask)
    return F, present


def write_people_take(
    out_dir: str | os.PathLike,
    people: list[SynthPerson],
    rig: Rig,
    *,
    rate: float,
    options: SynthOptions | None = None,
    overwrite: bool = False,
) -> Take:
    """Render several people into every camera of a rig and write the take folder.

    The take is an ordinary one (``tracker.synth.writer.write_rendered_take``): images, union
    masks, calibration.toml, take.json, and truth.trc / truth_q.csv of person 0 (blank where
    absent). Besides: ``people/person_NN/{truth.trc, truth_q.csv, truth_body.urdf}`` and
    ``people/people.json``.

    Args:
        out_dir: the take folder.
        people: the persons, numbered in this order.
        rig: the cameras.
        rate: frame rate, Hz.
        options: the scene options (default ``SynthOptions()``).
        overwrite: replace the take entries of a non-empty folder.

    Raises:
        ValueError: no person, frame counts that differ, bad ``qs`` or ``present``.
    """
    opts = SynthOptions() if options is None else options
    F, present = _checked_people(people)
    qs = [_checked_qs(p.body, p.qs) for p in people]
    colours = [part_colours(p.body) * np.array(TINTS[i % len(TINTS)]) for i, p in enumerate(people)]
    colours = [np.clip(c, 0.0, 1.0) for c in colours]
    pixels = np.zeros((len(people), F, len(rig)), np.int64)  # unoccluded pixels per view
    alone = np.zeros((len(people), F, len(rig)), np.int64)  # pixels if rendered alone

    def render_frame(f: int):
        here = [i for i in range(len(people)) if present[i][f]]
        posed = [PosedCones.of(people[i].body, qs[i][f], colours[i]) for i in here]
        if not posed:  # nobody: an empty scene (no cone, no hit)
            return [(None, None) for _ in rig]
        cones = _together(posed)
        mine = np.concatenate([np.full(len(p), k) for k, p in enumerate(posed)])
        out = []
        for j, cam in enumerate(rig):
            r = render_cones(cones, cam, supersample=opts.supersample)
            lab = r.labels[r.labels >= 0]
            counts = np.bincount(mine[lab], minlength=len(here))
            for k, i in enumerate(here):
                pixels[i, f, j] = counts[k]
                alone[i, f, j] = int(np.count_nonzero(render_cones(posed[k], cam).labels >= 0))
            out.append((r, cones))
        return out

    truth = [np.stack([p.body.keypoints(q) for q in qq]) for p, qq in zip(people, qs, strict=True)]
    for t, m in zip(truth, present, strict=True):
        t[~m] = np.nan
    first = people[0].body
    take = write_rendered_take(
        out_dir, rig, F, render_frame, rate=rate, options=opts, truth_names=tuple(first.keypoint_names),
        truth_points=truth[0], truth_q=(qs[0], q_names(first.joint_names)),
        body_meta={"source": str(first.description.source), "nq": first.nq, "people": len(people),
                   "cones": [c.name for c in first.cones]},
        overwrite=overwrite,
    )  # fmt: skip
    folder = Path(out_dir) / "people"
    folder.mkdir(exist_ok=True)
    record = {"format": "tracker-synthetic-people", "n_frames": F, "cameras": list(rig.names),
              "min_view_pixels": MIN_VIEW_PIXELS, "people": []}  # fmt: skip
    for i, p in enumerate(people):
        d = folder / f"person_{i:02d}"
        d.mkdir(exist_ok=True)
        write_trc(d / "truth.trc", p.body.keypoint_names, truth[i], rate, decimals=TRC_DECIMALS)
        write_q_csv(d / "truth_q.csv", qs[i], q_names(p.body.joint_names))
        (d / "truth_body.urdf").write_text(p.body.description.xml)
        views = (pixels[i] >= MIN_VIEW_PIXELS).sum(axis=1)
        occluded = np.where(alone[i] > 0, 1.0 - pixels[i] / np.maximum(alone[i], 1), 0.0)
        frames = np.flatnonzero(present[i])
        record["people"].append({
            "person": i,
            "folder": f"people/person_{i:02d}",
            "present": [int(frames[0]), int(frames[-1])] if len(frames) else None,
            "views_per_frame": views.astype(int).tolist(),
            "occluded_fraction_max_per_view": dict(zip(rig.names, np.round(occluded.max(axis=0), 4).tolist(),
                                                       strict=True)),
        })  # fmt: skip
    write_text_atomic(folder / "people.json", json.dumps(record, indent=2) + "\n")
    return take


def synthesise_people_take(
    motions: list,
    out_dir: str | os.PathLike,
    placements: list[tuple[float, float, float]],
    *,
    cameras: int = 5,
    size: tuple[int, int] = (320, 240),
    frames: int = 40,
    windows: list[tuple[int, int] | None] | None = None,
    seed: int = 0,
    noise: float = 3.0,
) -> Take:
    """A take of several people, each a motion clip retargeted onto our body (IK).

    Args:
        motions: per person a TRC path, a shipped clip's name or a Trc (30 Hz clips; each is
            looped in place to ``frames`` when shorter).
        out_dir: the take folder (overwritten if it is a previous take).
        placements: per person (x, y, yaw in degrees): the clip's first Hip position and
            heading (``placed``).
        cameras: a ring of this many cameras (``Rig.ring``, radius 4 m).
        size: image (width, height), pixels.
        frames: F.
        windows: per person None (always there) or (first, stop): present in frames
            first <= f < stop only.
        seed, noise: the scene's seed and sensor noise (grey levels).
    """
    from tracker.ik.subject import fit_sequence
    from tracker.io.trc import read_trc
    from tracker.synth.clip import loop_clip, looped_frames, shipped_clip

    if len(placements) != len(motions):
        raise ValueError(f"placements: {len(placements)} for {len(motions)} motions")
    windows = windows or [None] * len(motions)
    if len(windows) != len(motions):
        raise ValueError(f"windows: {len(windows)} for {len(motions)} motions")
    people, rate = [], None
    for motion, (x, y, yaw), window in zip(motions, placements, windows, strict=True):
        trc = motion if isinstance(motion, Trc) else read_trc(shipped_clip(motion))
        loops = 1
        while looped_frames(trc.n_frames, loops) < frames:
            loops += 1
        trc = placed(loop_clip(trc, loops), x, y, yaw).first(frames)
        body, qs, _ = fit_sequence(Body.from_urdf(), trc, restart=None)
        present = np.ones(frames, bool)
        if window is not None:
            present[:] = False
            present[window[0] : window[1]] = True
        people.append(SynthPerson(body, qs, present))
        rate = rate or trc.rate
    rig = Rig.ring(cameras, size)
    options = SynthOptions(noise_sigma=noise, seed=seed, background_frames=5)
    return write_people_take(out_dir, people, rig, rate=rate, options=options, overwrite=True)
