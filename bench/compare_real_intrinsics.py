"""Our intrinsics from Pose2Sim's real checkerboard images against two references: Pose2Sim's
own result from the same images (``Calib_scene.toml``) and the Qualisys calibration of the same
four cameras (``Calib.qca.txt``).

    pip download --no-deps pose2sim==0.10.30 -d /tmp/p2s && cd /tmp/p2s && \\
        python -c "import zipfile, glob; zipfile.ZipFile(glob.glob('*.whl')[0]).extractall('.')"
    python bench/compare_real_intrinsics.py /tmp/p2s/Pose2Sim/Demo_SinglePerson/calibration

Columns, per camera and reference: focal length difference (fx, fy, %), principal point
difference (px, the distance), the distortion difference (px: each pixel of a 40 px grid over
the whole image undistorted with our coefficients and distorted again with the reference's,
both through our K; the max over the image and within the area our boards covered), and our
RMS reprojection error with the views used. Qualisys' distortion is shown read the way
Pose2Sim reads it (``tracker.camera.qualisys``: its coefficients divided by 64) and as written
in the file.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
from pathlib import Path

import numpy as np

from tracker.camera.boards import Checkerboard
from tracker.camera.calibration_files import load_cameras
from tracker.camera.camera import Camera
from tracker.pipeline.camera_calibration import run_intrinsics
from tracker.pipeline.camera_views import camera_name


def distortion_px(K, dist_ours, dist_ref, pixels) -> np.ndarray:
    """(N,) pixel gaps: undistorted with ours, distorted with the reference's, through ``K``."""
    a = Camera("a", K, dist_ours, np.eye(3), np.zeros(3), (1, 1))
    b = Camera("b", K, dist_ref, np.eye(3), np.zeros(3), (1, 1))
    return np.linalg.norm(b.project(a.center + a.unproject(pixels)) - pixels, axis=1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("calibration", type=Path, help="Pose2Sim's Demo_SinglePerson/calibration folder")
    args = ap.parse_args()
    board = Checkerboard.from_text("4x7", 0.06)  # its Config.toml: 4 x 7 inner corners, 60 mm
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "intrinsics.toml"
        report = run_intrinsics(args.calibration / "intrinsics", board, out, say=lambda s: None)
        ours = {c.name: c for c in load_cameras(out)}
    refs = {
        "Pose2Sim": {camera_name(c.name): c for c in load_cameras(args.calibration / "Calib_scene.toml")},
        "Qualisys": {c.name: c for c in load_cameras(args.calibration / "Calib.qca.txt")},
    }
    raw = {n: Camera(n, c.K, c.dist * 64, c.R, c.t, c.size) for n, c in refs["Qualisys"].items()}
    print(f"machine: {platform.node()} {platform.machine()}, Python {platform.python_version()}")
    print(
        "| camera | reference | fx % | fy % | principal point px | distortion px (image / boards' area) | our RMS px | views used (found / images) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, cam in ours.items():
        rep = report["cameras"][name]
        w, h = cam.size
        u, v = np.meshgrid(np.arange(0, w, 40.0), np.arange(0, h, 40.0))
        grid = np.stack([u.ravel(), v.ravel()], axis=1)
        lo, hi = np.array(rep["seen_min_px"]), np.array(rep["seen_max_px"])
        inside = np.all((grid >= lo) & (grid <= hi), axis=1)
        rows = [("Pose2Sim", refs["Pose2Sim"][name]), ("Qualisys (/64, as Pose2Sim)", refs["Qualisys"][name]),
                ("Qualisys (as written)", raw[name])]  # fmt: skip
        for label, ref in rows:
            fx = 100 * (cam.K[0, 0] / ref.K[0, 0] - 1)
            fy = 100 * (cam.K[1, 1] / ref.K[1, 1] - 1)
            pp = float(np.linalg.norm(cam.K[:2, 2] - ref.K[:2, 2]))
            d = distortion_px(cam.K, cam.dist, ref.dist, grid)
            used = f"{len(rep['frames_used'])} ({rep['boards_found']} / {rep['frames']})"
            print(f"| {name} | {label} | {fx:+.2f} | {fy:+.2f} | {pp:.1f} | {d.max():.1f} / {d[inside].max():.1f} | "
                  f"{rep['rms_px']:.3f} | {used} |")  # fmt: skip
    dropped = {
        n: r["dropped_badly_fitted"] for n, r in report["cameras"].items() if r["dropped_badly_fitted"]
    }
    print(f"\nviews dropped as badly fitted: {json.dumps(dropped)}")


if __name__ == "__main__":
    main()
