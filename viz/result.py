"""A result folder opened for looking at: the run, its body and cameras, and its take.

A result folder (tracker.pipeline.track_take) holds body.urdf, calibration.toml, q.csv, keypoints.trc,
frames.csv and summary.json. The take it was tracked from is not part of the folder:
``summary.json``'s "take" names it, and ``take=`` overrides that.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tracker.body.body import Body
from tracker.camera.rig import Rig
from tracker.errors import FormatError
from tracker.io.qcsv import q_names, read_q_csv
from tracker.io.results import Results, read_results
from tracker.io.trc import read_trc


@dataclass(frozen=True)
class ResultView:
    """A result folder with what viewing it needs.

    Attributes:
        path: the result folder.
        results: the run (q, keypoints, diagnostics, summary).
        body: the body the run used (body.urdf).
        rig: the cameras (calibration.toml).
        q: (F, nq) the run's q in the body's column order.
        rate: frame rate, Hz (keypoints.trc).
        take: the take folder (None when unknown or missing).
    """

    path: Path
    results: Results
    body: Body
    rig: Rig
    q: np.ndarray
    rate: float
    take: Path | None

    def row_of_frame(self, frame: int) -> int:
        """Row of q for take frame ``frame`` (q.csv's ``frame`` column).

        Raises:
            FormatError: the run has no such frame (names the tracked range).
        """
        rows = np.flatnonzero(self.results.frames == int(frame))
        if not len(rows):
            f = self.results.frames
            raise FormatError(
                f"{self.path}: frame {frame} was not tracked; tracked frames {f.min()}-{f.max()}"
            )
        return int(rows[0])

    def require_take(self) -> Path:
        """The take folder, or a FormatError saying how to give one."""
        if self.take is None:
            hint = self.results.summary.get("take")
            where = (
                f"summary.json names {hint!r}, which does not exist" if hint else "summary.json names no take"
            )
            raise FormatError(f"{self.path}: the take folder is unknown ({where}); give it with --take")
        return self.take

    def truth(self) -> tuple[np.ndarray, Body] | None:
        """Ground truth for the tracked frames from the take: (F, nq) q in the body's order and the
        body it refers to (the take's truth_body.urdf when present), or None without truth_q.csv."""
        if self.take is None or not (self.take / "truth_q.csv").is_file():
            return None
        frames, q, names = read_q_csv(self.take / "truth_q.csv")
        truth_urdf = self.take / "truth_body.urdf"
        body = Body.from_urdf(truth_urdf) if truth_urdf.is_file() else self.body
        want = q_names(body.joint_names)
        if any(n not in names for n in want):
            return None
        row = {int(f): i for i, f in enumerate(frames)}
        keep = [row[int(f)] for f in self.results.frames if int(f) in row]
        if len(keep) != len(self.results.frames):
            return None
        return q[keep][:, [names.index(n) for n in want]], body


def load_result(result_dir: str | os.PathLike, take: str | os.PathLike | None = None) -> ResultView:
    """Open a result folder.

    Args:
        result_dir: the folder ``tracker track`` wrote.
        take: the take folder (default: summary.json's "take", if it exists).

    Raises:
        FormatError: not a result folder, body.urdf or calibration.toml missing, no frames, the
            given take does not exist, or q's columns do not match the body.
    """
    d = Path(result_dir)
    if not (d / "q.csv").is_file():
        raise FormatError(f"{d}: not a result folder (no q.csv)")
    for name in ("body.urdf", "calibration.toml"):
        if not (d / name).is_file():
            raise FormatError(f"{d / name}: missing; the result folder must keep the run's {name}")
    results = read_results(d)
    if len(results.frames) == 0:
        raise FormatError(f"{d / 'q.csv'}: no tracked frame")
    body = Body.from_urdf(d / "body.urdf")
    want = q_names(body.joint_names)
    missing = [n for n in want if n not in results.q_names]
    if missing:
        raise FormatError(f"{d / 'q.csv'}: columns missing for {d / 'body.urdf'}: {missing}")
    q = results.q[:, [results.q_names.index(n) for n in want]]
    take_dir: Path | None
    if take is not None:
        take_dir = Path(take)
        if not take_dir.is_dir():
            raise FormatError(f"take folder {take_dir} does not exist")
    else:
        hint = results.summary.get("take")
        take_dir = Path(hint) if hint and Path(hint).is_dir() else None
    rate = read_trc(d / "keypoints.trc").rate
    return ResultView(d, results, body, Rig.load(d / "calibration.toml"), q, rate, take_dir)
