"""From a motion-capture clip to a synthetic take folder (what ``tracker synth`` runs).

The clip (TRC, body keypoint names) is retargeted onto the body by IK (subject scaling
first), optionally looped, and rendered into a ring of cameras (or a given calibration) with
the synthetic scene of tracker.synth. The clip is centred horizontally on the ring's axis.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from tracker.body.body import Body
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


def loop_clip(trc: Trc, loops: int) -> Trc:
    """Repeat a looping clip ``loops`` times, carrying the root forward.

    Each repeat drops the first frame (equal to the previous repeat's last pose up to the
    root's displacement) and is shifted horizontally by the clip's root displacement.
    """
    if loops <= 1:
        return trc
    hip = trc.names.index("Hip") if "Hip" in trc.names else 0
    shift = trc.points[-1, hip] - trc.points[0, hip]
    shift[2] = 0.0
    parts = [trc.points] + [trc.points[1:] + k * shift for k in range(1, loops)]
    points = np.concatenate(parts)
    dt = 1.0 / trc.rate
    n = len(points)
    return Trc(trc.names, points, np.arange(n) * dt, np.arange(1, n + 1), trc.rate, trc.units)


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
) -> dict:
    """Write a synthetic take of a motion clip; returns a small description of it.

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
    """
    for option, value, low in (("cameras", cameras, 1), ("loop", loop, 1), ("frames", frames, 1)):
        if value is not None and not value >= low:
            raise OptionError(option, f"an integer >= {low}", value)
    trc = motion if isinstance(motion, Trc) else read_trc(shipped_clip(motion))
    trc = centred(loop_clip(trc, loop))
    if frames is not None:
        n = min(int(frames), trc.points.shape[0])
        trc = Trc(trc.names, trc.points[:n], trc.times[:n], trc.frame_numbers[:n], trc.rate, trc.units)
    rig = Rig.load(rig_path) if rig_path else Rig.ring(cameras, size)
    # no cold restarts: the rendered motion must be smooth (a restart can switch a straight
    # limb to another spin branch between two frames)
    body, qs, results = fit_sequence(body or Body.from_urdf(), trc, restart=None)
    ik_mm = [1e3 * r.mean for r in results]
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
    }
