"""``tracker cameras intrinsics`` and ``tracker cameras extrinsics``: a calibration folder
(``tracker.pipeline.camera_views``) to a Pose2Sim/anipose TOML file and a report.

- ``run_intrinsics``: per camera, K and distortion from its board views -> ``intrinsics.toml``
  (rotation and translation zero) and ``<out>_report.json``.
- ``run_extrinsics``: the rig from simultaneous board views, bundle-adjusted ->
  ``calibration.toml`` (what ``Rig.load`` and ``tracker track`` read), ``<out>_report.json``
  and ``<out>_rig.png`` (``tracker.pipeline.rig_picture``).

Every figure in the reports is in pixels (RMS reprojection errors) or metres (poses).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from tracker.camera.boards import Board
from tracker.camera.calibration_files import load_cameras, save_toml
from tracker.camera.camera import Camera
from tracker.camera.extrinsics import calibrate_extrinsics
from tracker.camera.intrinsics import MAX_VIEWS, Intrinsics, calibrate_intrinsics, coverage
from tracker.errors import CalibrationError, FormatError, FrameCountMismatch
from tracker.pipeline.camera_views import (
    CameraViews,
    camera_name,
    camera_sources,
    find_boards,
    no_board_error,
)
from tracker.pipeline.rig_picture import board_outline, draw_rig
from tracker.util.atomic import write_text_atomic

#: Default most frames examined per camera (evenly spaced through a longer video or folder).
MAX_FRAMES = 200


def report_path(out: Path, what: str) -> Path:
    """``calibration.toml`` -> ``calibration_report.json`` (what = "report.json"), ``_rig.png``."""
    return out.with_name(f"{out.stem}_{what}")


def _intrinsics_entry(cam: CameraViews, intr: Intrinsics) -> dict:
    frames = sorted(cam.views)
    seen = [cam.views[frames[i]].corners_px for i in intr.used]  # the area the fit is good for
    return {
        "rms_px": intr.rms_px,
        "size": list(intr.size),
        "fx_px": float(intr.K[0, 0]), "fy_px": float(intr.K[1, 1]),
        "cx_px": float(intr.K[0, 2]), "cy_px": float(intr.K[1, 2]),
        "distortion": [float(d) for d in intr.dist],
        "frames": cam.n_frames,
        "boards_found": len(cam.views),
        "rejected": cam.rejection_counts(),
        "frames_used": [cam.files[frames[i]] for i in intr.used],
        "view_rms_px": [float(e) for e in intr.view_rms_px],
        "dropped_badly_fitted": [cam.files[frames[i]] for i in intr.dropped],
        "image_coverage": coverage([cam.views[frames[i]] for i in intr.used], intr.size),
        "seen_min_px": np.vstack(seen).min(axis=0).tolist(),
        "seen_max_px": np.vstack(seen).max(axis=0).tolist(),
    }  # fmt: skip


def _fit_camera(board: Board, cam: CameraViews, max_views: int, fit_k3: bool, say) -> Intrinsics:
    frames = sorted(cam.views)
    intr = calibrate_intrinsics(board, [cam.views[i] for i in frames], cam.size, cam.name, max_views, fit_k3)
    dropped = (
        f", dropped {len(intr.dropped)} badly fitted ({', '.join(cam.files[frames[i]] for i in intr.dropped)})"
        if intr.dropped
        else ""
    )
    say(f"{cam.name}: RMS {intr.rms_px:.3f} px from {len(intr.used)} views{dropped}; "
        f"f = {intr.K[0, 0]:.1f}, {intr.K[1, 1]:.1f} px, c = ({intr.K[0, 2]:.1f}, {intr.K[1, 2]:.1f}) px")  # fmt: skip
    return intr


def run_intrinsics(
    folder: Path,
    board: Board,
    out: Path,
    max_frames: int = MAX_FRAMES,
    max_views: int = MAX_VIEWS,
    max_blur_px: float | None = None,
    fit_k3: bool = False,
    partial: bool = False,
    say: Callable[[str], None] = print,
) -> dict:
    """Each camera's intrinsics from its folder or video; writes ``out`` and its report.

    Raises:
        CalibrationError: a camera with no usable board (unless ``partial``: left out, said),
            too few views, or images of different sizes.
    """
    out = _writable(out)
    report: dict = {"board": board.describe(), "cameras": {}, "left_out": {}}
    cams = []
    for name, path in camera_sources(folder):
        cam = find_boards(board, name, path, max_frames, **_blur(max_blur_px))
        say(f"{name}: {cam.summary()}")
        try:
            if not cam.views:
                raise no_board_error(cam)
            intr = _fit_camera(board, cam, max_views, fit_k3, say)
        except CalibrationError as e:
            if not partial:
                raise
            say(f"warning: {name} left out (--partial): {e}")
            report["left_out"][name] = str(e)
            continue
        cams.append(Camera(name, intr.K, intr.dist, np.eye(3), np.zeros(3), intr.size))
        report["cameras"][name] = _intrinsics_entry(cam, intr)
    if not cams:
        raise CalibrationError(f"{folder}: no camera could be calibrated")
    save_toml(cams, out)
    write_text_atomic(report_path(out, "report.json"), json.dumps(report, indent=2) + "\n")
    say(f"wrote {out} and {report_path(out, 'report.json')}")
    return report


def _writable(out: Path) -> Path:
    """``out``, checked before the work: its folder must exist."""
    out = Path(out)
    if not out.parent.is_dir():
        raise FormatError(
            f"{out}: its folder {out.parent} does not exist (create it, or choose another --out)"
        )
    return out


def _blur(max_blur_px: float | None) -> dict:
    return {} if max_blur_px is None else {"max_blur_px": max_blur_px}


def _fitted_or_none(board: Board, cam: CameraViews, partial: bool, say) -> Intrinsics | None:
    """The camera's intrinsics from its views; None if it has none, or (``partial``) if they
    cannot be fitted (said)."""
    if not cam.views:
        return None
    try:
        return _fit_camera(board, cam, MAX_VIEWS, False, say)
    except CalibrationError as e:
        if not partial:
            raise
        say(f"warning: {cam.name} left out (--partial): {e}")
        return None


def _given_intrinsics(path: Path, cams: list[CameraViews]) -> list[Intrinsics]:
    known = {camera_name(c.name): c for c in load_cameras(path)}
    out = []
    for cam in cams:
        c = known.get(cam.name)
        if c is None:
            raise CalibrationError(f"{path}: no camera {cam.name!r} (cameras: {', '.join(known)})")
        if cam.size != (0, 0) and tuple(c.size) != tuple(cam.size):
            raise CalibrationError(f"{path}: camera {cam.name!r} is {c.size[0]}x{c.size[1]} px, "
                                   f"its images in {cam.path} are {cam.size[0]}x{cam.size[1]}")  # fmt: skip
        out.append(
            Intrinsics(
                c.K, c.dist, c.size, float("nan"), (), np.zeros(0), (), np.zeros((0, 3)), np.zeros((0, 3))
            )
        )
    return out


def run_extrinsics(
    folder: Path,
    board: Board,
    out: Path,
    intrinsics: Path | None = None,
    world: str = "board",
    floor_frame: int | None = None,
    partial: bool = False,
    max_frames: int | None = None,
    max_blur_px: float | None = None,
    say: Callable[[str], None] = print,
) -> dict:
    """The rig from simultaneous board views; writes ``out``, its report and the rig's picture.

    Args:
        intrinsics: a TOML whose cameras' K and distortion are kept (default: fitted from
            these same views, camera by camera).
        world: ``"board"`` (the floor board: ``floor_frame``, default the frame most cameras
            see it in) or ``"camera"`` (the first camera's frame).
        partial: calibrate the cameras that can be, leave the others out (said, and in the report).

    Raises:
        CalibrationError, FrameCountMismatch: naming the camera, file or frame.
    """
    out = _writable(out)
    sources = camera_sources(folder)
    if len(sources) < 2:
        raise CalibrationError(f"{folder}: one camera ({sources[0][0]}); the extrinsics need two or more")
    cams = [find_boards(board, name, path, max_frames, **_blur(max_blur_px)) for name, path in sources]
    for cam in cams:
        say(f"{cam.name}: {cam.summary()}")
    counts = {c.name: c.n_frames for c in cams}
    if len(set(counts.values())) > 1:
        raise FrameCountMismatch(counts, "frames", [str(c.path) for c in cams])
    names = [c.name for c in cams]
    blind = [c for c in cams if not c.views]
    if blind and not partial:
        raise no_board_error(blind[0])
    if intrinsics is not None:
        intr = _given_intrinsics(Path(intrinsics), cams)
    else:
        intr = [_fitted_or_none(board, c, partial, say) for c in cams]
    views = {(k, i): v for k, c in enumerate(cams) for i, v in c.views.items() if intr[k] is not None}
    if all(x is None for x in intr):
        raise CalibrationError(f"{folder}: no camera's intrinsics could be fitted")
    # a camera without intrinsics has no views left: calibrate_extrinsics leaves it out (partial);
    # it only needs a placeholder in the list
    intr = [x if x is not None else next(y for y in intr if y is not None) for x in intr]
    ext = calibrate_extrinsics(
        board, intr, names, views, world=world, floor_placement=floor_frame, partial=partial
    )
    for name in ext.left_out:
        say(f"warning: {name} left out (--partial): it shares no board view with the calibrated cameras")
    save_toml(ext.cameras, out)
    shared = {
        f"{names[i]}-{names[j]}": int(ext.shared[i, j])
        for i in range(len(names))
        for j in range(i + 1, len(names))
    }
    first = cams[0]
    outline = board_outline(board)
    report = {
        "board": board.describe(),
        "world": "floor board" if ext.world_placement is not None else f"camera {ext.cameras[0].name}",
        "floor_frame": None
        if ext.world_placement is None
        else first.files.get(ext.world_placement, ext.world_placement),
        "intrinsics": str(intrinsics) if intrinsics is not None else "fitted from these views",
        "rms_px": ext.rms_px,
        "board_views_shared": shared,
        "board_views": {c.name: len(c.views) for c in cams},
        "frames_adjusted": len(ext.placements),
        "left_out": list(ext.left_out),
        "camera_centres_m": {c.name: [float(v) for v in c.center] for c in ext.cameras},
        "up": "z" if ext.world_placement is not None else "-y",
        "board_outlines_m": [
            np.round((T[:3, :3] @ outline.T).T + T[:3, 3], 6).tolist() for T in ext.board_poses
        ],
    }
    write_text_atomic(report_path(out, "report.json"), json.dumps(report, indent=2) + "\n")
    floor = ext.placements.index(ext.world_placement) if ext.world_placement in ext.placements else None
    draw_rig(
        ext.cameras,
        board,
        ext.board_poses,
        report_path(out, "rig.png"),
        floor,
        up_is_z=ext.world_placement is not None,
    )
    for name, rms in ext.rms_px.items():
        say(f"{name}: RMS {rms:.3f} px after bundle adjustment")
    say("board views shared: " + ", ".join(f"{k} {v}" for k, v in shared.items()))
    say(f"wrote {out}, {report_path(out, 'report.json')} and {report_path(out, 'rig.png')}")
    return report
