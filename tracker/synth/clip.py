"""From a motion-capture clip to a synthetic take folder (what ``tracker synth`` runs).

The clip (TRC, body keypoint names) is retargeted onto the body by IK (subject scaling
first), optionally looped, and rendered into a ring of cameras (or a given calibration) with
the synthetic scene of tracker.synth. The clip is centred horizontally on the ring's axis; a
looped clip keeps its place (``loop_clip``: each repeat's horizontal drift of the root is
removed), so that a long loop stays inside the ring. Takes that ``tracker track`` would refuse
(fewer than two cameras) are refused here, and a warning says when fewer than two views see
the whole subject in some frame.
"""

from __future__ import annotations

import warnings
from importlib import resources
from pathlib import Path

import numpy as np

from tracker.body.body import Body
from tracker.camera.camera import MIN_DEPTH
from tracker.camera.rig import Rig
from tracker.errors import FormatError, OptionError
from tracker.ik import fit_sequence
from tracker.io.trc import Trc, read_trc
from tracker.synth.scene import SynthOptions
from tracker.synth.writer import write_synthetic_take
from tracker.util.progress import FrameProgress


def shipped_clip(name) -> Path:
    """Path of a motion clip: an existing TRC file, else a clip shipped with the package, named
    with or without ".trc" ("walk", "walk.trc", "kick").

    Raises:
        FormatError: neither a file nor a shipped clip (the message lists the shipped clips).
    """
    given = Path(name)
    if given.is_file():
        return given
    stem = given.stem if given.suffix.lower() == ".trc" else given.name
    path = Path(str(resources.files("tracker").joinpath("data", f"{stem}.trc")))
    if given.parent == Path(".") and path.is_file():
        return path
    shipped = ", ".join(sorted(p.stem for p in path.parent.glob("*.trc")))
    raise FormatError(f"{name}: no such TRC file, nor a shipped clip (shipped clips: {shipped})")


def loop_clip(trc: Trc, loops: int, carry_root: bool = False) -> Trc:
    """Repeat a looping clip ``loops`` times: ``looped_frames(F, loops)`` frames.

    Each repeat drops its first frame (the previous repeat's last pose, up to the root's
    displacement). By default every repeat starts where the first did: the clip's net
    horizontal displacement of the root (Hip, else the first marker) is removed linearly over
    its frames, as on a treadmill, so that the seams stay smooth and a long loop stays where
    the clip is (the feet slide back a little while on the ground). ``carry_root``: each repeat
    is shifted on by that displacement instead (the subject walks on, out of a ring of cameras
    after a few loops).
    """
    if loops <= 1:
        return trc
    hip = trc.names.index("Hip") if "Hip" in trc.names else 0
    shift = trc.points[-1, hip] - trc.points[0, hip]
    shift = np.where(np.isfinite(shift), shift, 0.0)  # a root missing at an end: no drift known
    shift[2] = 0.0
    if carry_root:
        parts = [trc.points] + [trc.points[1:] + k * shift for k in range(1, loops)]
    else:
        ramp = np.linspace(0.0, 1.0, len(trc.points))[:, None, None] * shift  # (F, 1, 3)
        still = trc.points - ramp  # the last frame's root is the first frame's
        parts = [still] + [still[1:]] * (loops - 1)
    points = np.concatenate(parts)
    dt = 1.0 / trc.rate
    n = len(points)
    return Trc(trc.names, points, np.arange(n) * dt, np.arange(1, n + 1), trc.rate, trc.units)


def looped_frames(n_frames: int, loops: int) -> int:
    """Frames of a clip of ``n_frames`` looped ``loops`` times (``loop_clip``)."""
    return n_frames + (max(loops, 1) - 1) * max(n_frames - 1, 0)


def frame_count_note(name: str, n_frames: int, loops: int, asked: int) -> str | None:
    """Why a synthetic take of ``name`` (``n_frames`` frames, looped ``loops`` times) has fewer
    frames than the ``asked`` ones, and how to get them; None when it has them."""
    got = looped_frames(n_frames, loops)
    if asked <= got:
        return None
    if n_frames < 2:
        return f"{asked} frames asked, but {name} has {n_frames} frame: wrote {got}"
    need = 1 + -(-(asked - n_frames) // (n_frames - 1))  # ceil
    how = f"--loop {need} gives {looped_frames(n_frames, need)}"
    if loops <= 1:
        return (f"{asked} frames asked, but {name} has {n_frames}: wrote {got}; {how} "
                f"(each repeat adds {n_frames - 1}: its first frame is the previous repeat's last)")  # fmt: skip
    return (f"{asked} frames asked, but --loop {loops} of {name}'s {n_frames} frames makes {got} "
            f"({n_frames} + {loops - 1} x {n_frames - 1}: each repeat drops its first frame, the "
            f"previous repeat's last pose): wrote {got}; {how}, cut to {asked} by --frames")  # fmt: skip


def views_seeing(rig: Rig, points_world: np.ndarray) -> np.ndarray:
    """(F,) per frame, the number of cameras whose image holds all of its points (in front of
    the camera and inside the image; ``tracker.track.checks.capture_counts`` per point).

    Args:
        rig: the cameras.
        points_world: (F, K, 3) metres, e.g. the body's keypoints at each frame.
    """
    P = np.asarray(points_world, float)
    flat = P.reshape(-1, 3)
    counts = np.zeros(P.shape[0], int)
    for cam in rig.cameras:
        xc = cam.to_camera(flat)
        px = cam.project_camera(xc)
        w, h = cam.size
        inside = (
            (xc[:, 2] > MIN_DEPTH)
            & (px[:, 0] >= 0)
            & (px[:, 1] >= 0)
            & (px[:, 0] <= w - 1)
            & (px[:, 1] <= h - 1)
        )
        counts += inside.reshape(P.shape[:2]).all(axis=1)
    return counts


def synth_rig(cameras: int, size: tuple[int, int], rig_path=None) -> Rig:
    """The cameras of a synthetic take: the calibration at ``rig_path``, else a ring of
    ``cameras`` at ``size``.

    Raises:
        OptionError: fewer than two cameras (``tracker track`` needs two views).
    """
    if not rig_path and not cameras >= 2:
        raise OptionError("cameras", "an integer >= 2 (tracker track needs two views at least)", cameras)
    rig = Rig.load(rig_path) if rig_path else Rig.ring(cameras, size)
    if len(rig) < 2:
        raise OptionError("--rig", "a calibration of two cameras or more (tracker track needs two views)",
                          str(rig_path))  # fmt: skip
    return rig


def warn_few_views(rig: Rig, points_world: np.ndarray, hint: str = "") -> np.ndarray:
    """Warn when, in some frame, fewer than 2 cameras see all of ``points_world`` (F, K, 3)
    metres (``views_seeing``); returns the indices of those frames."""
    views = views_seeing(rig, points_world)
    few = np.flatnonzero(views < 2)
    if len(few):
        first = int(few[0])
        warnings.warn(
            f"synth: in {len(few)} of {len(views)} frames fewer than 2 cameras see the whole subject "
            f"(every keypoint inside the image; frame {first}: {views[first]} of {len(rig)}), and "
            f"tracker track needs two views{hint}",
            stacklevel=3,
        )
    return few


def centred(trc: Trc) -> Trc:
    """The clip moved horizontally so that its mean pelvis position is at x = y = 0."""
    hip = trc.names.index("Hip") if "Hip" in trc.names else 0
    offset = np.nanmean(trc.points[:, hip], axis=0)
    offset[2] = 0.0
    return Trc(trc.names, trc.points - offset, trc.times, trc.frame_numbers, trc.rate, trc.units)


def synthesise_take(
    motion,
    out_dir,
    *,
    cameras: int = 6,
    size: tuple[int, int] = (640, 480),
    rig_path=None,
    frames: int | None = None,
    loop: int = 1,
    seed: int = 0,
    noise: float = 3.0,
    clutter: int = 0,
    body: Body | None = None,
    progress: bool = False,
    motion_up: str = "auto",
    carry_root: bool = False,
) -> dict:
    """Write a synthetic take of a motion clip; returns a small description of it (with
    ``frames_note``: why it has fewer frames than ``frames`` asked, or None, and
    ``frames_few_views``: frames in which fewer than two cameras see the whole subject, which
    a warning names).

    Args:
        motion: TRC path, a shipped clip's name ("walk", ``shipped_clip``), or a Trc.
        out_dir: the take folder (overwritten if it is a previous take).
        cameras: ring size when no rig is given.
        size: image size (width, height) of the ring.
        rig_path: calibration TOML to use instead of a ring.
        frames: keep the first N frames (after looping).
        loop: repeat a looping clip N times.
        seed: scene and noise seed.
        noise: sensor noise sigma, grey levels.
        clutter: number of random shapes in the background.
        body: the body (default: the shipped model), scaled to the clip by IK.
        progress: draw a progress bar on stderr (when it is a terminal).
        motion_up: the motion TRC's vertical axis: "auto" (told from its markers,
            ``tracker.io.vertical``), "z" or "y" (``--motion-up``).
        carry_root: loops walk on instead of staying in place (``loop_clip``).

    Raises:
        OptionError: fewer than two cameras (``tracker track`` needs two views), a loop or a
            frame count under 1.
    """
    for option, value, low in (("loop", loop, 1), ("frames", frames, 1)):
        if value is not None and not value >= low:
            raise OptionError(option, f"an integer >= {low}", value)
    rig = synth_rig(cameras, size, rig_path)
    source = motion if isinstance(motion, Trc) else shipped_clip(motion)
    trc = source if isinstance(source, Trc) else read_trc(source, up=motion_up, flag="--motion-up")
    name = "the clip" if isinstance(source, Trc) else Path(source).name
    note = None if frames is None else frame_count_note(name, trc.n_frames, loop, int(frames))
    trc = centred(loop_clip(trc, loop, carry_root))
    if frames is not None:
        n = min(int(frames), trc.points.shape[0])
        trc = trc.first(n)
    # no cold restarts: the rendered motion must be smooth (a restart can switch a straight
    # limb to another spin branch between two frames)
    body, qs, results = fit_sequence(body or Body.from_urdf(), trc, restart=None)
    ik_mm = [1e3 * r.mean for r in results]
    hint = "; without --carry-root the loops stay in place" if carry_root and loop > 1 else ""
    few = warn_few_views(rig, np.array([body.keypoints(q) for q in qs]), hint)
    options = SynthOptions(noise_sigma=noise, clutter=clutter, seed=seed, background_frames=5)

    report = FrameProgress("synth", bool(progress))
    write_synthetic_take(
        out_dir, body, qs, rig, rate=trc.rate, options=options, progress=report, overwrite=True
    )
    # the rendered (subject-scaled) body: the model's ground truth, for diagnostics
    (Path(out_dir) / "truth_body.urdf").write_text(body.description.xml)
    return {
        "take": str(out_dir),
        "frames": int(len(qs)),
        "cameras": list(rig.names),
        "rate": trc.rate,
        "ik_mean_residual_mm": {"mean": float(np.mean(ik_mm)), "max": float(np.max(ik_mm))},
        "frames_note": note,
        "frames_few_views": int(len(few)),
    }
