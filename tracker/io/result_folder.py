"""A result folder as a whole: the run that holds it, the files the tracker owns in it, and
whether an interrupted run in it can be continued.

- ``hold_result_folder``: an exclusive lock (``<out>/.lock``, ``fcntl.flock``) held by a run
  for as long as it writes, so that a second run into the same folder refuses in one line
  instead of interleaving its rows with the first's.
- ``OWNED``, ``clear_result``: the files a tracking run (and the commands that write into its
  folder by default: ``tracker eval``'s plot, ``tracker export``'s files) leave there;
  ``--force`` removes those and nothing else.
- ``check_resumable``: the integrity checks ``--resume`` runs before continuing (field counts,
  frames consecutive from 0, q.csv / frames.csv / keypoints.trc agreeing), naming the file and
  the line of the first fault.
"""

from __future__ import annotations

import csv
import math
import os
import shutil
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from tracker.errors import FormatError, TrackingError

try:
    import fcntl
except ImportError:  # not POSIX: no lock (the folder is then as unguarded as before)
    fcntl = None

LOCK_NAME = ".lock"

#: What the tracker writes into a result folder: the run's files (tracker.io.results,
#: tracker.io.detections, tracker.pipeline.track_take), ``tracker eval``'s plot
#: (viz.plots.RUN_FIGURE) and ``tracker export``'s default files (tracker.io.export.FORMATS).
OWNED = (
    "q.csv", "keypoints.trc", "frames.csv", "summary.json", "run.json", "body.urdf",
    "calibration.toml", "keypoints2d.csv", "tracking.png",
    "motion.bvh", "motion.mot", "body.osim", "markers.trc", "markers.c3d",
)  # fmt: skip
#: Folders the tracker owns in a result folder (the copy an interrupted --resume keeps).
OWNED_FOLDERS = (".resume",)


def clear_result(out_dir: Path) -> list[str]:
    """Remove what the tracker owns in ``out_dir`` (``OWNED``, ``OWNED_FOLDERS``, and the
    temporary files of an interrupted atomic write of one of them); any other file stays. The
    names removed."""
    out_dir = Path(out_dir)
    removed = []
    for name in OWNED:
        if (out_dir / name).is_file():
            (out_dir / name).unlink()
            removed.append(name)
    for name in OWNED_FOLDERS:
        if (out_dir / name).is_dir():
            shutil.rmtree(out_dir / name)
            removed.append(name + "/")
    for path in out_dir.glob(".*.tmp"):  # tracker.util.atomic's ".<name>.<random>.tmp"
        if path.is_file() and any(path.name.startswith(f".{n}.") for n in OWNED):
            path.unlink()
            removed.append(path.name)
    return removed


@contextmanager
def hold_result_folder(out_dir: Path) -> Iterator[None]:
    """Hold ``out_dir`` for one run (created if needed; a folder it created and left empty is
    removed again at the end). Where the file system has no locks, a warning says so and
    the run goes on unguarded.

    Raises:
        TrackingError: another process holds the folder (its process id, the lock file).
    """
    out_dir = Path(out_dir)
    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / LOCK_NAME
    fd = _lock(path, out_dir) if fcntl is not None else None
    try:
        yield
    finally:
        if fd is not None:
            # removed while still held: a process that opened this file meanwhile sees, once
            # it gets the lock, that the path is no longer its file, and starts again (_lock)
            try:
                path.unlink()
            except OSError:
                pass
            os.close(fd)
        if created:
            try:
                out_dir.rmdir()  # only if empty: a run that stopped before writing anything
            except OSError:
                pass


def _lock(path: Path, out_dir: Path) -> int | None:
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip()
            os.close(fd)
            who = f" (process {holder})" if holder.isdigit() else ""
            raise TrackingError(
                f"{out_dir}: another tracker run{who} is writing into this folder (it holds "
                f"{path}); wait for it to end, or give another --out"
            ) from None
        except OSError as exc:  # a file system without locks (some network mounts)
            os.close(fd)
            path.unlink(missing_ok=True)
            warnings.warn(
                f"{out_dir}: cannot lock the folder ({exc.strerror or exc}): a second run into it "
                "would not be noticed",
                stacklevel=4,
            )
            return None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            return fd
        os.close(fd)  # the previous holder removed it as we opened it: take the new one


# --- integrity of an interrupted run ----------------------------------------------------------


def _fault(path: Path, line: int, what: str) -> FormatError:
    return FormatError(
        f"{path}: line {line}: {what}; --resume cannot continue this folder (did two runs write "
        "into it?): --force starts the run again"
    )


def complete_lines(path: Path) -> list[str]:
    """The lines of a text file that were completely written (ended by a newline)."""
    if not path.is_file():
        return []
    text = path.read_text(encoding="utf-8", errors="replace")
    return [ln for ln in text.splitlines(keepends=True) if ln.endswith("\n")]


def _check_csv(path: Path, lines: Sequence[str], header: Sequence[str] | None, numeric: bool) -> int:
    """Rows of a q.csv / frames.csv: each as many fields as its header, frames 0, 1, 2, ...
    (and every field a finite number when ``numeric``); the number of rows."""
    if not lines:
        return 0
    rows = list(csv.reader(lines))
    names = rows[0]
    if header is not None and list(names) != list(header):
        raise _fault(path, 1, f"header {','.join(names)[:60]!r}..., expected {','.join(header)[:60]!r}...")
    if names[:1] != ["frame"]:
        raise _fault(path, 1, "the header does not start with 'frame'")
    for i, row in enumerate(rows[1:]):
        line = i + 2
        if len(row) != len(names):
            raise _fault(path, line, f"{len(row)} fields, the header has {len(names)}")
        try:
            frame = int(row[0])
            if numeric and not all(math.isfinite(float(v)) for v in row[1:]):
                raise ValueError
        except ValueError:
            raise _fault(path, line, "a field that is not a finite number") from None
        if frame != i:
            raise _fault(path, line, f"frame {frame}, expected {i} (frames are consecutive from 0)")
    return len(rows) - 1


def _check_trc(path: Path, lines: Sequence[str]) -> int:
    """Rows of the result's keypoints.trc (``TrcWriter``: five header lines and a blank one):
    2 + 3 K fields each, ``Frame#`` 1, 2, 3, ...; the number of rows."""
    if len(lines) < 6:
        return 0
    keys, values = lines[1].rstrip("\r\n").split("\t"), lines[2].rstrip("\r\n").split("\t")
    try:
        markers = int(dict(zip(keys, values, strict=False))["NumMarkers"])
    except (KeyError, ValueError):
        raise _fault(path, 3, "no NumMarkers in the header") from None
    for i, text in enumerate(lines[6:]):
        line, cells = i + 7, text.rstrip("\r\n").split("\t")
        if len(cells) != 2 + 3 * markers:
            raise _fault(
                path, line, f"{len(cells)} fields, the header's {markers} markers make {2 + 3 * markers}"
            )
        if cells[0].strip() != str(i + 1):
            raise _fault(path, line, f"Frame# {cells[0].strip()!r}, expected {i + 1}")
    return len(lines) - 6


def check_resumable(folder: Path, frame_fields: Sequence[str]) -> None:
    """Check the files of an interrupted run before ``--resume`` continues it: every complete
    line of q.csv and frames.csv has its header's field count and frames 0, 1, 2, ... (q.csv:
    finite numbers), keypoints.trc's rows match its header, and the three files hold the same
    frames, give or take the one being written when the run stopped. The last line of a file,
    when it has no newline (cut off), is ignored.

    Raises:
        FormatError: naming the file and the line of the first fault, or the files that
            disagree.
    """
    q_path, f_path, t_path = folder / "q.csv", folder / "frames.csv", folder / "keypoints.trc"
    counts = {
        q_path: _check_csv(q_path, complete_lines(q_path), None, numeric=True),
        f_path: _check_csv(f_path, complete_lines(f_path), frame_fields, numeric=False),
        t_path: _check_trc(t_path, complete_lines(t_path)),
    }
    if counts[q_path] and not (f_path.is_file() and t_path.is_file()):
        missing = f_path if not f_path.is_file() else t_path
        raise FormatError(
            f"{missing}: missing beside {q_path} ({counts[q_path]} frames); --force starts the run again"
        )
    low, high = min(counts.values()), max(counts.values())
    if high - low > 1:  # one frame's rows are written one file after the other
        said = ", ".join(f"{p.name} {n}" for p, n in counts.items())
        raise FormatError(
            f"{folder}: the result files disagree on the frames they hold ({said}); --resume cannot "
            "continue this folder (did two runs write into it?): --force starts the run again"
        )
