"""Writing synthetic takes: render a motion into every camera of a rig as a take folder.

The layout is the one :func:`tracker.io.take.open_take` reads (docs/formats.md).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np

from tracker.body.body import Body
from tracker.camera.rig import Rig
from tracker.errors import EvidenceError, FormatError
from tracker.io.qcsv import q_names, write_q_csv
from tracker.io.take import TAKE_FORMAT_VERSION, Take, frame_name, read_take
from tracker.io.trc import Trc, write_trc
from tracker.synth.raycast import PosedCones
from tracker.synth.render import render
from tracker.synth.scene import Scene, SynthOptions
from tracker.util.atomic import write_text_atomic

#: What write_synthetic_take(overwrite=True) removes from an existing folder (and nothing else).
_TAKE_ENTRIES = ("images", "masks", "background", "calibration.toml", "truth.trc", "truth_q.csv", "take.json")
#: Decimals of truth.trc (metres): 1e-10 m, far below any tracking error.
TRC_DECIMALS = 10


def _check_camera_names(rig: Rig, where: Path) -> None:
    for name in rig.names:
        if name in (".", "..") or any(ch in name for ch in '/\\:*?"<>|\0') or name != name.strip():
            raise FormatError(f"{where}: camera name {name!r} cannot be a folder name")


def _prepare_folder(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise FormatError(f"{out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    if not any(out.iterdir()):
        return
    if not overwrite:
        raise FormatError(f"{out}: folder is not empty (pass overwrite=True to replace a take)")
    for name in _TAKE_ENTRIES:
        p = out / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        elif p.exists() or p.is_symlink():
            p.unlink()


def _write_png(path: Path, image: np.ndarray) -> None:
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise EvidenceError(f"{path}: PNG encoding failed")
    data.tofile(path)


def _checked_qs(body: Body, qs) -> np.ndarray:
    qs = np.array(qs, dtype=float)
    if qs.ndim == 1:
        qs = qs[None]
    if qs.ndim != 2 or qs.shape[1] != body.nq or len(qs) == 0:
        raise ValueError(f"qs: expected shape (F, {body.nq}) with F >= 1, got {np.shape(qs)}")
    if not np.all(np.isfinite(qs)):
        raise ValueError("qs: non-finite configuration values")
    norm = np.linalg.norm(qs[:, 3:7], axis=1)
    if np.any(np.abs(norm - 1) > 1e-6):
        f = int(np.argmax(np.abs(norm - 1)))
        raise ValueError(
            f"qs: frame {f}: root quaternion (qx, qy, qz, qw) has norm {norm[f]:.9g}, expected 1"
        )
    return qs


def _truth_points(body: Body, qs: np.ndarray, truth_keypoints) -> tuple[tuple[str, ...], np.ndarray]:
    if truth_keypoints is None:
        return tuple(body.keypoint_names), np.stack([body.keypoints(q) for q in qs])
    if isinstance(truth_keypoints, Trc):
        names, P = truth_keypoints.names, np.asarray(truth_keypoints.points)
    else:
        names, P = tuple(body.keypoint_names), np.asarray(truth_keypoints, float)
    if P.shape != (len(qs), len(names), 3):
        raise ValueError(
            f"truth_keypoints: expected shape ({len(qs)}, {len(names)}, 3) (F, K, 3), got {P.shape}"
        )
    return tuple(names), P


def write_synthetic_take(
    out_dir: str | os.PathLike,
    body: Body,
    qs: np.ndarray,
    rig: Rig,
    *,
    rate: float,
    options: SynthOptions | None = None,
    truth_keypoints: np.ndarray | Trc | None = None,
    progress: Callable[[int, int], None] | None = None,
    overwrite: bool = False,
) -> Take:
    """Render a motion into every camera of a rig and write it as a take folder.

    Files are written in this order: calibration.toml, background frames, then frame by frame
    the images (and masks) of every camera, then truth.trc, truth_q.csv and last take.json, so a
    folder with a take.json is complete.

    Args:
        out_dir: the take folder; created if needed, must be empty unless ``overwrite``.
        body: the body model that is rendered (the same one ``qs`` refer to).
        qs: (F, nq) configurations, one per frame (a single (nq,) is one frame).
        rig: the cameras; their names become the folder names.
        rate: frame rate, Hz.
        options: the synthetic-scene options (default ``SynthOptions()``).
        truth_keypoints: what truth.trc holds: None (default) the rendered body's keypoints at
            each q, ``body.keypoint_names``; or (F, K, 3) metres in ``body.keypoint_names``
            order; or a Trc of F frames (its names).
        progress: called as ``progress(frames_done, n_frames)`` after each frame.
        overwrite: replace the take entries of a non-empty folder (other files are kept).

    Returns:
        the take, read back from the folder.

    Raises:
        ValueError: on bad ``qs``, ``rate`` or ``truth_keypoints``.
        FormatError: the folder is not empty (without ``overwrite``), a camera name cannot be
            a folder name.
    """
    opts = SynthOptions() if options is None else options
    qs = _checked_qs(body, qs)
    names, points = _truth_points(body, qs, truth_keypoints)

    def render_frame(f: int):
        cones = PosedCones.of(body, qs[f])
        return [(render(body, qs[f], cam, supersample=opts.supersample, cones=cones), cones) for cam in rig]

    body_meta = {"source": str(body.description.source), "nq": body.nq, "cones": [c.name for c in body.cones]}
    return write_rendered_take(
        out_dir, rig, len(qs), render_frame, rate=rate, options=opts, truth_names=names,
        truth_points=points, truth_q=(qs, q_names(body.joint_names)), body_meta=body_meta,
        progress=progress, overwrite=overwrite,
    )  # fmt: skip


def write_rendered_take(
    out_dir: str | os.PathLike,
    rig: Rig,
    n_frames: int,
    render_frame: Callable[[int], list],
    *,
    rate: float,
    options: SynthOptions | None = None,
    truth_names: tuple[str, ...],
    truth_points: np.ndarray,
    truth_q: tuple[np.ndarray, list[str]] | None = None,
    body_meta: dict | None = None,
    progress: Callable[[int, int], None] | None = None,
    overwrite: bool = False,
) -> Take:
    """Write a take folder of frames that ``render_frame`` renders (the writer of every
    synthetic take: the cones, a mesh).

    Args:
        out_dir: the take folder; created if needed, must be empty unless ``overwrite``.
        rig: the cameras; their names become the folder names.
        n_frames: F.
        render_frame: ``render_frame(f)`` -> per camera of the rig, ``(Render, cones)``: the
            body's render in that camera and the ``PosedCones`` that cast its floor shadow (or
            None: no shadow); a Render None is the empty scene (nobody, an empty mask).
        rate: frame rate, Hz.
        options: the synthetic-scene options (default ``SynthOptions()``).
        truth_names, truth_points: truth.trc's markers and (F, K, 3) positions, metres.
        truth_q: (qs (F, nq), column names) written to truth_q.csv, or None (no q truth).
        body_meta: take.json's "body" entry.
        progress: called as ``progress(frames_done, n_frames)`` after each frame.
        overwrite: replace the take entries of a non-empty folder (other files are kept).
    """
    opts = SynthOptions() if options is None else options
    if not isinstance(opts, SynthOptions):
        raise ValueError(f"options: expected SynthOptions, got {type(opts).__name__}")
    if not (isinstance(rate, (int, float, np.floating)) and math.isfinite(rate) and rate > 0):
        raise ValueError(f"rate: expected a positive number of Hz, got {rate!r}")
    out = Path(out_dir)
    points = np.asarray(truth_points, float)
    if points.shape != (n_frames, len(truth_names), 3):
        raise ValueError(
            f"truth_points: expected shape ({n_frames}, {len(truth_names)}, 3), got {points.shape}"
        )
    _check_camera_names(rig, out)
    _prepare_folder(out, overwrite)
    rig.save(out / "calibration.toml")
    scene = Scene(rig, opts)
    F = n_frames
    dirs = ["images"] + (["masks"] if opts.masks else []) + (["background"] if opts.background_frames else [])
    for d in dirs:
        for cam in rig.names:
            (out / d / cam).mkdir(parents=True, exist_ok=True)

    # PNG encoding releases the GIL: encode and write on a worker thread while rendering on
    with ThreadPoolExecutor(max_workers=max(1, min(4, (os.cpu_count() or 2) - 1))) as pool:
        pending = []

        def write(path: Path, image: np.ndarray) -> None:
            pending.append(pool.submit(_write_png, path, image))

        def drain(limit: int) -> None:
            while len(pending) > limit:
                pending.pop(0).result()

        for i in range(opts.background_frames):
            for j, cam in enumerate(rig.names):
                write(out / "background" / cam / frame_name(i), scene.background_frame(j, i))
        for f in range(F):
            for j, (cam, (r, cones)) in enumerate(zip(rig, render_frame(f), strict=True)):
                write(out / "images" / cam.name / frame_name(f), scene.compose(j, f, r, cones))
                if opts.masks:  # r None: nobody in the frame
                    mask = np.zeros((cam.height, cam.width), bool) if r is None else r.mask
                    write(out / "masks" / cam.name / frame_name(f), np.where(mask, 255, 0).astype(np.uint8))
            drain(4 * len(rig))  # bounded memory: at most a few frames in flight
            if progress is not None:
                progress(f + 1, F)
        drain(0)

    write_trc(out / "truth.trc", truth_names, points, rate, decimals=TRC_DECIMALS)
    if truth_q is not None:
        write_q_csv(out / "truth_q.csv", truth_q[0], truth_q[1])
    meta = {
        "format": "tracker-take",
        "version": TAKE_FORMAT_VERSION,
        "n_frames": F,
        "rate": float(rate),
        "cameras": list(rig.names),
        "synthetic": True,
        "generator": {"name": "tracker.synth", "options": dataclasses.asdict(opts)},
        "seed": int(opts.seed),
        "body": body_meta or {},
    }
    write_text_atomic(out / "take.json", json.dumps(meta, indent=2) + "\n")
    return read_take(out)
