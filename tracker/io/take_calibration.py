"""A take's calibration: which file it is (:func:`calibration_path`) and which of its cameras
a run uses (:func:`select_cameras`).

The file is ``calibration.toml`` in the take folder (Pose2Sim / anipose TOML, ``Rig.save``),
else the one calibration file in the take folder (Qualisys ``.qca.txt``) or in its
``calibration/`` folder (``.toml`` or ``.qca.txt``, Pose2Sim's layout), else one shared by the
trials of a session, in a folder up to :data:`PARENT_CALIBRATION_LEVELS` above the take
(``session/calibration/*.toml``). Several candidates are an error. ``tracker.io.take.open_take``
loads it with ``Rig.load``; docs/formats.md gives the take folder's layout.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from tracker.camera.rig import Rig
from tracker.errors import FormatError, OptionError


def calibration_path(take_dir: Path) -> Path:
    """The take's calibration file: ``calibration.toml``, else the one calibration file (TOML
    or Qualisys ``.qca.txt``) in the take folder or its ``calibration/`` folder (Pose2Sim's
    layout), else a calibration shared by a session folder above (:func:`_parent_calibration`).

    Raises:
        FormatError: no take folder, no calibration, or several candidates.
    """
    take_dir = Path(take_dir)
    if not take_dir.is_dir():
        raise FormatError(f"{take_dir}: no such take folder")
    if (take_dir / "calibration.toml").is_file():
        return take_dir / "calibration.toml"
    found = []
    for folder in (take_dir, take_dir / "calibration"):
        if folder.is_dir():
            found += sorted(p for p in folder.glob("*.qca.txt") if p.is_file())
            if folder != take_dir:
                found += sorted(p for p in folder.glob("*.toml") if p.is_file())
    if not found:
        shared = _parent_calibration(take_dir)
        if shared is not None:
            return shared
        raise FormatError(
            f"{take_dir}: no calibration.toml in the take folder (nor a .toml or Qualisys .qca.txt "
            f"in calibration/, nor in the {PARENT_CALIBRATION_LEVELS} folders above)"
        )
    if len(found) > 1:
        raise FormatError(f"{take_dir}: several calibration files ({', '.join(map(str, found))}); keep one")
    return found[0]


#: How many folders above a take ``calibration_path`` looks in for a shared calibration.
PARENT_CALIBRATION_LEVELS = 2


def _parent_calibration(take_dir: Path) -> Path | None:
    """A calibration shared by the trials of a session (Pose2Sim's batch layout,
    ``session/calibration/*.toml`` above ``session/<participant>/<trial>/``): the nearest of the
    take's parent folders, up to :data:`PARENT_CALIBRATION_LEVELS` above it, that holds a
    ``calibration.toml`` or a ``calibration/`` folder. None when none does.

    Raises:
        FormatError: that folder's ``calibration/`` holds several candidates (or none).
    """
    for parent in list(take_dir.resolve().parents)[:PARENT_CALIBRATION_LEVELS]:
        if (parent / "calibration.toml").is_file():
            return parent / "calibration.toml"
        folder = parent / "calibration"
        if folder.is_dir():
            found = sorted(p for p in (*folder.glob("*.qca.txt"), *folder.glob("*.toml")) if p.is_file())
            if len(found) != 1:
                listed = ", ".join(map(str, found)) or "none"
                raise FormatError(
                    f"{take_dir}: the shared calibration folder {folder} must hold one .toml or "
                    f".qca.txt file, it holds {listed}"
                )
            return found[0]
    return None


def select_cameras(rig: Rig, cameras: Sequence[str] | None, calib: Path) -> tuple[Rig, tuple[str, ...]]:
    """The rig restricted to ``cameras`` (kept in the calibration's order), and the names left out.

    Raises:
        OptionError: a name the calibration ``calib`` does not have, a repeated name, or fewer
            than two cameras.
    """
    if cameras is None:
        return rig, ()
    wanted = [str(c) for c in cameras]
    unknown = [c for c in wanted if c not in rig.names]
    if unknown:
        raise OptionError("--cameras", f"cameras of {calib.name} ({', '.join(rig.names)})", ",".join(unknown))
    if len(set(wanted)) != len(wanted) or len(wanted) < 2:
        raise OptionError("--cameras", "two or more different camera names", ",".join(wanted))
    kept = Rig(tuple(cam for cam in rig.cameras if cam.name in wanted))
    return kept, tuple(n for n in rig.names if n not in wanted)
