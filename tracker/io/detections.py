"""keypoints2d.csv: the 2-D keypoints a segmenter detected on the subject, per frame and camera.

One row per (frame, camera) whose detection the tracker accepted as the subject:
``frame, camera, <name>_x, <name>_y, <name>_c`` for every name of ``DETECTOR_NAMES``, in
pixels of the original images (the calibration's resolution) and the detector's confidence in
[0, 1]. It is written frame by frame (a line per row, flushed), like q.csv.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from tracker.body.keypoint_names import DETECTOR_NAMES
from tracker.errors import FormatError

FILENAME = "keypoints2d.csv"
HEADER = ["frame", "camera"] + [f"{n}_{a}" for n in DETECTOR_NAMES for a in ("x", "y", "c")]


class DetectionWriter:
    """Appends detections to ``<folder>/keypoints2d.csv`` (a new file unless ``append``)."""

    def __init__(self, folder: Path, append: bool = False):
        path = Path(folder) / FILENAME
        keep = append and path.is_file()
        self._file = open(path, "a" if keep else "w", newline="", encoding="utf-8")  # noqa: SIM115
        self._csv = csv.writer(self._file, lineterminator="\n")
        if not keep:
            self._csv.writerow(HEADER)
            self._file.flush()

    def write(self, frame: int, camera: str, pixels: np.ndarray, confidence: np.ndarray) -> None:
        """One detection: (K, 2) pixels and (K,) confidences, DETECTOR_NAMES order."""
        row: list = [int(frame), camera]
        for p, c in zip(np.asarray(pixels, float), np.asarray(confidence, float), strict=True):
            row += [f"{p[0]:.2f}", f"{p[1]:.2f}", f"{c:.3f}"] if np.isfinite(p).all() else ["", "", "0"]
        self._csv.writerow(row)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def read_detections(path: Path) -> dict[tuple[int, str], tuple[np.ndarray, np.ndarray]]:
    """(frame, camera) -> ((K, 2) pixels, NaN where missing; (K,) confidences).

    Raises:
        FormatError: a header that is not keypoints2d.csv's, or a malformed value (line named).
    """
    path = Path(path)
    out = {}
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header != HEADER:
            raise FormatError(f"{path}: not a keypoints2d.csv (header {header[:4] if header else None} ...)")
        for line, row in enumerate(reader, start=2):
            if len(row) != len(HEADER):
                break  # a row cut by an interruption
            try:
                values = np.array([float(v) if v != "" else np.nan for v in row[2:]]).reshape(-1, 3)
                out[(int(row[0]), row[1])] = (values[:, :2], np.nan_to_num(values[:, 2]))
            except ValueError:
                raise FormatError(f"{path}: line {line}: not a number") from None
    return out
