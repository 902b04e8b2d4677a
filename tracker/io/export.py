"""Export a result folder's motion to the tools people use: BVH (animation), OpenSim (.osim
model and .mot coordinates on it).

``tracker export result/ --format bvh|mot|osim --out FILE`` runs :func:`export_result`.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from tracker.errors import FormatError

#: Formats :func:`export_result` writes, with their default file name in the result folder.
FORMATS = {
    "bvh": "motion.bvh",
    "mot": "motion.mot",
    "osim": "body.osim",
    "trc": "markers.trc",
    "c3d": "markers.c3d",
}
#: The up axis of each format when none is given.
DEFAULT_UP = {"bvh": "y", "trc": "y"}


def export_result(
    result_dir: str | os.PathLike,
    fmt: str,
    out_path: str | os.PathLike | None = None,
    *,
    units: str = "cm",
    up: str | None = None,
    rest: str = "tpose",
    pad: bool = True,
) -> Path:
    """Write the tracked motion of a result folder as BVH, .mot, .osim or marker files.

    Args:
        result_dir: the result folder (q.csv, keypoints.trc, body.urdf).
        fmt: "bvh", "mot" (coordinates of the "osim" model) or "osim" (the body as an OpenSim
            model), "trc" or "c3d" (markers, ``tracker.io.markers``: Pose2Sim's Head).
        out_path: the file to write (default ``<result_dir>/`` and the name in FORMATS).
        units: BVH only: "cm" (default) or "m".
        rest: BVH only: "tpose" (default) or "zero" (``tracker.io.bvh_skeleton.bvh_skeleton``).
        pad: BVH only: three rotation channels per rotating joint (default, what Blender reads).
        up: BVH, TRC, C3D: "y" (Pose2Sim's axes, ``tracker.io.axes``; the default of BVH and
            TRC) or "z" (the default of C3D, the labs' habit).

    Returns:
        the path written.

    Raises:
        FormatError: unknown format, missing body.urdf, q columns that do not match the body.
    """
    from tracker.body.body import Body
    from tracker.io.results import read_results
    from tracker.io.trc import read_trc

    if fmt not in FORMATS:
        raise FormatError(f"export: unknown format {fmt!r}; formats: {', '.join(FORMATS)}")
    d = Path(result_dir)
    if not d.is_dir():
        raise FormatError(f"export: {d} is not a result folder")
    results = read_results(d)
    if len(results.frames) == 0:
        raise FormatError(f"{d / 'q.csv'}: no tracked frame to export")
    rate = read_trc(d / "keypoints.trc").rate
    out = Path(out_path) if out_path is not None else d / FORMATS[fmt]
    if fmt == "mot":
        from tracker.io.mot import write_mot

        write_mot(
            out, results.q_names, results.q, rate, times=results.frames / rate, name=d.name or "tracker"
        )
        return out
    urdf = d / "body.urdf"
    if not urdf.is_file():
        raise FormatError(f"{urdf}: missing; {fmt} export needs the body the run used")
    body = Body.from_urdf(urdf)
    qs = _q_in_body_order(results, body, d / "q.csv")
    up = DEFAULT_UP.get(fmt, "z") if up is None else up
    if fmt == "trc":
        from tracker.io.markers import export_markers
        from tracker.io.trc import write_trc

        names, points = export_markers(body, qs)
        write_trc(
            out, names, points, rate, times=results.frames / rate, up=up, frame_numbers=results.frames + 1
        )
        return out
    if fmt == "c3d":
        from tracker.io.c3d import write_c3d
        from tracker.io.markers import export_markers

        names, points = export_markers(body, qs)
        return write_c3d(out, names, points, rate, first_frame=int(results.frames[0]) + 1, up=up)
    if fmt == "osim":
        from tracker.io.osim import write_osim

        return write_osim(out, body, name=d.name or "tracker")
    from tracker.io.bvh import write_bvh

    write_bvh(out, body, qs, rate, units=units, up=up, rest=rest, pad=pad)
    return out


def _q_in_body_order(results, body, where: Path) -> np.ndarray:
    """results.q with its columns in the body's q order (matched by name)."""
    from tracker.io.qcsv import q_names

    want = q_names(body.joint_names)
    missing = [n for n in want if n not in results.q_names]
    if missing:
        raise FormatError(f"{where}: columns missing for the body {body.description.source}: {missing}")
    return results.q[:, [results.q_names.index(n) for n in want]]
