"""``tracker cameras intrinsics`` and ``tracker cameras extrinsics``: their arguments
(``add_cameras_parser``) and what they run (``tracker.pipeline.camera_calibration``).

    tracker cameras intrinsics DIR --checkerboard 4x7 --square 0.06 --out intrinsics.toml
    tracker cameras extrinsics DIR --charuco 5x7 --square 0.04 --marker 0.03 \\
        --intrinsics intrinsics.toml --out calibration.toml
"""

from __future__ import annotations

import argparse
from pathlib import Path

from tracker.errors import OptionError, TrackerError


def _board_args(s: argparse.ArgumentParser) -> None:
    g = s.add_argument_group("board")
    kind = g.add_mutually_exclusive_group(required=True)
    kind.add_argument("--checkerboard", metavar="COLSxROWS",
                      help="a checkerboard of COLS x ROWS inner corners, e.g. 4x7 (Pose2Sim's intrinsics_corners_nb)")  # fmt: skip
    kind.add_argument("--charuco", metavar="COLSxROWS",
                      help="a ChArUco board of COLS x ROWS squares, e.g. 5x7 (with --marker, --dictionary)")  # fmt: skip
    g.add_argument("--square", required=True, metavar="M", help="side of a square, metres (e.g. 0.06)")
    g.add_argument("--marker", metavar="M", help="ChArUco: side of a marker, metres")
    g.add_argument("--dictionary", default="DICT_4X4_50",
                   help="ChArUco: OpenCV's ArUco dictionary (default %(default)s)")  # fmt: skip
    g.add_argument("--legacy-charuco", action="store_true",
                   help="ChArUco: a board made with OpenCV < 4.6 (an even number of rows starting with a marker)")  # fmt: skip
    g.add_argument("--max-blur", type=float, default=None, metavar="PX",
                   help="reject boards whose edges rise (10-90%%) over more than PX pixels and over a tenth of "
                        "the corner spacing (default 6)")  # fmt: skip


def _board(args):
    from tracker.camera.boards import CharucoBoard, Checkerboard

    if args.checkerboard:
        return Checkerboard.from_text(args.checkerboard, args.square)
    if args.marker is None:
        raise OptionError("--marker", "given with --charuco (the marker side, metres)", None)
    return CharucoBoard.from_text(
        args.charuco, args.square, args.marker, args.dictionary, args.legacy_charuco
    )


def _positive(flag: str, value):
    if value is not None and value < 1:
        raise OptionError(flag, "an integer >= 1", value)
    return value


def cmd_intrinsics(args) -> int:
    from tracker.pipeline.camera_calibration import run_intrinsics

    board = _board(args)
    run_intrinsics(Path(args.dir), board, Path(args.out), max_frames=_positive("--max-frames", args.max_frames),
                   max_views=_positive("--max-views", args.max_views), max_blur_px=args.max_blur,
                   fit_k3=args.k3, partial=args.partial)  # fmt: skip
    return 0


def cmd_extrinsics(args) -> int:
    from tracker.pipeline.camera_calibration import run_extrinsics

    board = _board(args)
    if args.floor_frame is not None and args.floor_frame < 0:
        raise OptionError("--floor-frame", "a frame number >= 0", args.floor_frame)
    html = None
    if args.html is not None:
        try:
            from viz.rig_view import save_rig_html as html
        except ImportError as exc:
            raise TrackerError(f"--html needs the viz extra (pip install 'tracker[viz]'): {exc}") from None
    report = run_extrinsics(Path(args.dir), board, Path(args.out), intrinsics=args.intrinsics, world=args.world,
                            floor_frame=args.floor_frame, partial=args.partial,
                            max_frames=_positive("--max-frames", args.max_frames), max_blur_px=args.max_blur)  # fmt: skip
    if html is not None:
        from tracker.camera.rig import Rig

        path = html(Rig.load(args.out), report["board_outlines_m"], args.html, up_is_z=report["up"] == "z")
        print(f"wrote {path} (meshcat: the cameras, the boards and a body for scale; opens offline)")
    return 0


def add_cameras_parser(sub) -> None:
    """``tracker cameras {intrinsics,extrinsics}`` under the main parser's sub-commands."""
    p = sub.add_parser("cameras", help="calibrate the cameras from checkerboard or ChArUco images or videos")
    cams = p.add_subparsers(dest="cameras_command", required=True)

    s = cams.add_parser(
        "intrinsics", help="each camera's K and distortion -> intrinsics.toml (Pose2Sim/anipose)"
    )
    s.add_argument(
        "dir", help="one folder of images or one video per camera (Pose2Sim's int_cam01_img/ ... works)"
    )
    _board_args(s)
    s.add_argument("--out", required=True, help="the TOML to write (its report: OUT_report.json beside it)")
    s.add_argument("--max-frames", type=int, default=200,
                   help="frames examined per camera, evenly spaced (default %(default)s)")  # fmt: skip
    s.add_argument("--max-views", type=int, default=40,
                   help="board views fitted per camera, chosen to cover the image (default %(default)s)")  # fmt: skip
    s.add_argument(
        "--k3", action="store_true", help="also fit the third radial coefficient (wide-angle lenses)"
    )
    s.add_argument(
        "--partial", action="store_true", help="leave out a camera that cannot be calibrated (said)"
    )
    s.set_defaults(func=cmd_intrinsics)

    s = cams.add_parser(
        "extrinsics", help="every camera's pose from simultaneous board views -> calibration.toml"
    )
    s.add_argument("dir", help="one folder of images or one video per camera, frame i of each taken at once")
    _board_args(s)
    s.add_argument("--intrinsics", default=None,
                   help="TOML of the cameras' K and distortion, kept fixed (default: fitted from these views)")  # fmt: skip
    s.add_argument("--out", required=True,
                   help="the calibration to write (OUT_report.json and OUT_rig.png beside it)")  # fmt: skip
    s.add_argument("--world", choices=["board", "camera"], default="board",
                   help="world frame: on the board laid on the floor (origin at its first corner, Z up), or "
                        "the first camera's (default %(default)s)")  # fmt: skip
    s.add_argument("--floor-frame", type=int, default=None, metavar="N",
                   help="the frame (0-based) in which the board lies on the floor (default: the one most cameras see it in)")  # fmt: skip
    s.add_argument("--max-frames", type=int, default=None,
                   help="frames examined per camera, evenly spaced (default: all)")  # fmt: skip
    s.add_argument("--partial", action="store_true",
                   help="calibrate the cameras that share board views, leave the others out (said)")  # fmt: skip
    s.add_argument("--html", default=None, metavar="FILE",
                   help="also write the rig as a meshcat page (extra viz): cameras, boards, a body for scale")  # fmt: skip
    s.set_defaults(func=cmd_extrinsics)
