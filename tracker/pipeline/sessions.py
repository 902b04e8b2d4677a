"""Which folders of a session are takes (``tracker batch``; Pose2Sim's session layout).

    ROOT/
      calibration/calib.toml       shared by the trials below it
      P01/walk_1/videos/...        a take: images/ or videos/
      P01/walk_1/init.trc          optional: its start pose
      P02/jump/images/...

A take folder holds images/ or videos/ and a calibration: its own, or one shared by a folder
above (``tracker.io.take_calibration.calibration_path``). Its start is its ``init.trc`` when it has one,
else the automatic start.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from tracker.errors import FormatError

#: The file a take folder's own start pose is read from (its first frame, by IK).
INIT_TRC = "init.trc"
#: Folders of a take that are never takes themselves, nor searched for takes.
_NOT_TAKES = frozenset({"calibration", "images", "videos", "masks", "background"})


@dataclass(frozen=True)
class TakeJob:
    """One take of a batch.

    Attributes:
        name: the take folder relative to ROOT, ``/``-separated (``P01/walk_1``).
        take_dir: the take folder, absolute.
        out_dir: its result folder, ``OUT/<name>``, absolute.
        init_trc: its ``init.trc``, or None (the automatic start).
        problem: why the folder cannot be tracked (no calibration, ...), or None.
    """

    name: str
    take_dir: Path
    out_dir: Path
    init_trc: Path | None = None
    problem: str | None = None

    @property
    def start(self) -> str:
        """``init.trc`` or ``auto``: how the take starts."""
        return INIT_TRC if self.init_trc is not None else "auto"


def find_takes(root, out) -> list[TakeJob]:
    """Every take folder under ``root`` (``root`` itself included), in name order.

    A take folder has ``images/`` or ``videos/``; its calibration is found by
    ``calibration_path`` (the take's own, or a parent's shared one). A folder with images but
    no usable calibration is returned with its ``problem``. Take folders are not searched
    further, nor hidden folders, a take's own subfolders or ``out``.

    Raises:
        FormatError: ``root`` is not a folder.
    """
    from tracker.io.take_calibration import calibration_path

    root, out = Path(root).resolve(), Path(out).resolve()
    if not root.is_dir():
        raise FormatError(f"{root}: no such folder (the batch's ROOT)")
    jobs = []
    for folder, subdirs, _ in os.walk(root):
        here = Path(folder)
        if here == out:
            subdirs[:] = []
            continue
        if (here / "images").is_dir() or (here / "videos").is_dir():
            subdirs[:] = []
            name = here.relative_to(root).as_posix()
            problem = None
            try:
                calibration_path(here)
            except FormatError as exc:
                problem = str(exc)
            init = here / INIT_TRC
            jobs.append(TakeJob(name, here, out / name, init if init.is_file() else None, problem))
            continue
        subdirs[:] = sorted(d for d in subdirs if not d.startswith(".") and d not in _NOT_TAKES)
    return sorted(jobs, key=lambda j: j.name)
