"""Which folders of a session are takes (``tracker batch``; Pose2Sim's session layout).

    ROOT/
      calibration/calib.toml       shared by the trials below it
      P01/walk_1/videos/...        a take: images/ or videos/
      P01/walk_1/init.trc          optional: its start pose (``--init NAME``: another file name)
      P02/jump/images/...

A take folder holds images/ or videos/ and a calibration: its own, or one shared by a folder
above (``tracker.io.take_calibration.calibration_path``). Its start is its ``init.trc`` (or the
file ``tracker batch --init NAME`` names, e.g. a synthetic take's ``truth.trc``) when it has one,
else the automatic start.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from tracker.errors import FormatError, OptionError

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
        init_trc: its start TRC (``init.trc``, or the file ``init_name`` names), or None (the
            automatic start).
        problem: why the folder cannot be tracked (no calibration, ...), or None.
        init_name: the start TRC's name in each take folder (``tracker batch --init``).
    """

    name: str
    take_dir: Path
    out_dir: Path
    init_trc: Path | None = None
    problem: str | None = None
    init_name: str = INIT_TRC

    @property
    def start(self) -> str:
        """The start TRC's name (``init.trc``, ``truth.trc``, ...) or ``auto``: how the take starts."""
        return self.init_name if self.init_trc is not None else "auto"


def check_init_name(name: str) -> str:
    """``name`` as a start TRC looked up in every take folder: a relative path inside it.

    Raises:
        OptionError: an absolute path, or one leaving the take folder.
    """
    path = Path(name)
    if not name or path.is_absolute() or ".." in path.parts:
        raise OptionError("init", "a file name looked up in each take folder (e.g. truth.trc)", name)
    return path.as_posix()


def find_takes(root, out, init: str = INIT_TRC) -> list[TakeJob]:
    """Every take folder under ``root`` (``root`` itself included), in name order; each starts
    from its file ``init`` (``check_init_name``) when it has one.

    A take folder has ``images/`` or ``videos/``; its calibration is found by
    ``calibration_path`` (the take's own, or a parent's shared one). A folder with images but
    no usable calibration is returned with its ``problem``. Take folders are not searched
    further, nor hidden folders, a take's own subfolders or ``out``.

    Raises:
        FormatError: ``root`` is not a folder.
        OptionError: ``init`` is not a relative file name.
    """
    from tracker.io.take_calibration import calibration_path

    init = check_init_name(init)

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
            start = here / init
            jobs.append(TakeJob(name, here, out / name, start if start.is_file() else None, problem, init))
            continue
        subdirs[:] = sorted(d for d in subdirs if not d.startswith(".") and d not in _NOT_TAKES)
    return sorted(jobs, key=lambda j: j.name)


def start_lines(rows, init: str | None) -> list[str]:
    """The report's lines on which takes of batch.csv's ``rows`` started automatically: one
    line per take when ``init`` (``--init``) named a file, one for them all otherwise (most
    sessions have no init.trc)."""
    auto = [r["take"] for r in rows if r.get("start") == "auto" and r.get("attempts")]  # 0: nothing sent
    if not auto:
        return []
    if init is not None:
        return [f"batch: {take}: no {init} in its folder: the automatic start" for take in auto]
    return [f"batch: the automatic start for {len(auto)} take(s) without {INIT_TRC} in their folder "
            "(--init NAME names another start TRC, e.g. truth.trc)"]  # fmt: skip
