"""The ``tracker`` command's argument parser: ``build_parser``, the tracking flags that several
commands share (``_solver_args``) and the small argument types.

Defaults of the tracking options are read from the option classes (SolverOptions,
TrackerOptions, RunOptions), never retyped here. Each sub-command's ``func`` is its
``tracker.cli.commands.cmd_<name>``; ``view`` and ``overlay`` come from ``viz.cli`` when it imports.
"""

from __future__ import annotations

import argparse
import math

from tracker.cli.commands import (
    cmd_batch,
    cmd_body,
    cmd_calibrate,
    cmd_demo,
    cmd_eval,
    cmd_export,
    cmd_synth,
    cmd_track,
)
from tracker.util.sizes import parse_size

#: ``tracker export --format``: what each file is for (``tracker.io.export.FORMATS`` names the
#: default files), listed in ``tracker --help`` and ``tracker export --help``.
EXPORT_FORMATS = {
    "bvh": "the skeleton's animation for Blender, MotionBuilder (Y-up, cm, T-pose rest; motion.bvh)",
    "osim": "the subject's body as an OpenSim model (body.osim)",
    "mot": "the joint coordinates per frame, degrees, to load onto that osim model (motion.mot)",
    "trc": "the 3-D keypoints as markers for Pose2Sim and OpenSim (Y-up by default; markers.trc)",
    "c3d": "the same markers as C3D, for the labs' tools (Z-up by default; markers.c3d)",
}
EXPORTS_HELP = (
    "exports (tracker export RESULT --format F [--out FILE]; default files in RESULT/):\n"
    + "\n".join(f"  {name:5s} {what}" for name, what in EXPORT_FORMATS.items())
)


def _image_scale(text: str) -> float | str:
    if text == "auto":
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"image scale must be a number in (0, 1] or 'auto', got {text!r}"
        ) from None
    if not 0 < value <= 1:
        raise argparse.ArgumentTypeError(f"image scale must be in (0, 1], got {text!r}")
    return value


def _solver_args(p: argparse.ArgumentParser) -> None:
    from tracker.pipeline.options import RunOptions

    run = RunOptions()  # the defaults, written once in the option classes
    so, to = run.tracker.solver, run.tracker
    g = p.add_argument_group("solver")
    g.add_argument("--method", choices=["lm", "gn"], default=so.method,
                   help="Levenberg-Marquardt or Gauss-Newton (default %(default)s)")  # fmt: skip
    g.add_argument(
        "--max-iter", type=int, default=so.max_iter, help="iterations per frame (default %(default)s)"
    )
    g.add_argument("--no-sliding", action="store_true", help="drop the contour-generator sliding term B")
    g.add_argument("--samples", type=int, default=so.samples_per_line,
                   help="contour points per generator line (default %(default)s)")  # fmt: skip
    g.add_argument("--loss", choices=["huber", "truncated", "l2"], default=so.loss,
                   help="robust loss on the chamfer distances (default %(default)s)")  # fmt: skip
    g.add_argument("--loss-scale", type=float, default=so.loss_scale,
                   help="Huber delta / truncation, px (default %(default)s)")  # fmt: skip
    g.add_argument("--prior", type=float, default=so.prior,
                   help="weight of the prior toward the prediction (default %(default)s)")  # fmt: skip
    g.add_argument("--silhouette-weight", type=float, default=so.silhouette_weight,
                   help="weight of the image->model silhouette term (tracker.fit.silhouette_term: outline "
                        "pixels the model misses pull it outward); 0, the default, is the paper's one-sided "
                        "chamfer; 1 is measured in docs/results.md")  # fmt: skip
    g.add_argument("--prediction", choices=["velocity", "previous"], default=to.prediction,
                   help="constant velocity or the previous pose (default %(default)s)")  # fmt: skip
    g.add_argument("--no-limb-search", action="store_true",
                   help="do not search for lost limbs by silhouette agreement (tracker.fit.limbs)")  # fmt: skip
    g.add_argument("--paper-chamfer", action="store_true",
                   help="the paper's chamfer map D = DT(not S) + DT(not E) instead of the sub-pixel signed one")  # fmt: skip
    g.add_argument("--ignore-masks", action="store_true", help="background subtraction even if masks/ exist")
    from tracker.pipeline.options import SILHOUETTE_SOURCES

    g.add_argument("--silhouettes", choices=SILHOUETTE_SOURCES, default=run.silhouettes,
                   help="silhouette source: the take's masks/, its empty-scene background/, a learned "
                        "person segmenter (extra video), the take's own temporal median, or auto: the "
                        "first available in that order (default %(default)s)")  # fmt: skip
    g.add_argument("--no-keypoints", action="store_true",
                   help="leave the segmenter's 2-D keypoints out of the fit (chamfer term only)")  # fmt: skip
    g.add_argument("--keypoints-every", type=int, default=run.keypoints_every, metavar="K",
                   help="with the segmenter, each view runs the pose model (mask and keypoints) on one "
                        "frame in K, staggered over the views, and a light mask-only model on the others; "
                        "1: the pose model everywhere (speed and quality: docs/results.md; default %(default)s)")  # fmt: skip
    g.add_argument("--workers", type=int, default=run.workers,
                   help="threads building the cameras' evidence (default %(default)s)")  # fmt: skip
    g.add_argument("--look-ahead", choices=["auto", "off", "thread", "process"], default="auto",
                   help="who builds frame i + 1's evidence: a thread beside frame i's fit (auto, thread), a "
                        "separate process, or the frame loop when the frame asks (off). With masks or background "
                        "subtraction the results are the same to the bit in every case. With the segmenter "
                        "(real video) only thread starts the next detections early: it changes the results "
                        "slightly and is slower there (3.9-4.2 against 7.2-7.6 fps on the Pose2Sim demo), so "
                        "auto leaves it off; default %(default)s")  # fmt: skip
    g.add_argument("--fast-distances", action="store_true",
                   help="OpenCV's 5x5 chamfer mask for the distance maps (within 2%% of the exact "
                        "Euclidean ones; no faster than the compiled exact map, kept for comparison)")  # fmt: skip
    g.add_argument("--image-scale", default=run.image_scale, type=_image_scale,
                   help="process images at this fraction of their size, or 'auto': at most 600 rows, "
                        "e.g. 1920x1080 -> 960x540 (default %(default)s)")  # fmt: skip


def _up_flag(p: argparse.ArgumentParser, flag: str, what: str) -> None:
    """``--init-up`` and its kin: how a TRC's vertical axis is read (``tracker.io.vertical``)."""
    p.add_argument(flag, choices=["auto", "y", "z"], default="auto",
                   help=f"vertical axis of {what}: auto (default) tells it from the markers (head above "
                        "ankles) and converts a Y-up file (tracker export --format trc's, Pose2Sim's) to "
                        "Z-up, saying which it took; y or z forces it")  # fmt: skip


def _camera_list(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if len(names) < 2:
        raise argparse.ArgumentTypeError(f"two or more camera names separated by commas, got {text!r}")
    return names


def _camera_map(text: str) -> tuple[tuple[str, str], ...]:
    from tracker.errors import OptionError
    from tracker.io.camera_match import parse_camera_map

    try:
        return parse_camera_map(text)
    except OptionError as exc:
        raise argparse.ArgumentTypeError(f"{exc.expected}, got {exc.got!r}") from None


def _camera_map_arg(s: argparse.ArgumentParser) -> None:
    s.add_argument("--camera-map", type=_camera_map, default=None, metavar="CALIB=FOLDER,...",
                   help="the frame folder (images/FOLDER/ or videos/FOLDER.mp4) of calibration cameras named "
                        "otherwise, or a file of such pairs; default: equal names, else names that differ only "
                        "by decorations matched by camera number (int_cam01_img -> cam01), with a line saying so")  # fmt: skip


def _point(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"three numbers x,y,z in metres, got {text!r}")
    return values


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="tracker",
        description="Markerless multi-camera tracking from extremal contours",
        epilog=EXPORTS_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    from tracker import __version__

    p.add_argument("--version", action="version", version=f"tracker {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("demo", help="synthesise a take from a shipped clip, track it and evaluate")
    s.add_argument("--clip", default="walk", help="shipped clip: walk or kick (default walk)")
    s.add_argument("--cameras", type=int, default=6, help="ring of N cameras (default 6)")
    s.add_argument("--size", type=parse_size, default=(640, 480), help="image size WxH (default 640x480)")
    s.add_argument("--frames", type=int, default=None, help="frames to use (default: the whole clip)")
    s.add_argument("--out", default="demo_out",
                   help="folder for the take and the result (default ./demo_out, about 130 MB)")  # fmt: skip
    s.add_argument("--quiet", action="store_true",
                   help="print only the evaluation (no progress, no stage messages)")  # fmt: skip
    s.add_argument("--force", action="store_true",
                   help="write into an --out that holds other things than a previous demo (its take/ and "
                        "result/ are replaced, the rest stays); a previous demo's are replaced without it")  # fmt: skip
    _solver_args(s)
    s.add_argument("--use-masks", dest="ignore_masks", action="store_false",
                   help="use the rendered masks instead of background subtraction")  # fmt: skip
    s.set_defaults(func=cmd_demo, ignore_masks=True)

    s = sub.add_parser("body", help="print the body model's summary")
    s.add_argument("--urdf", default=None, help="URDF file (default: the shipped humanoid)")
    s.set_defaults(func=cmd_body)

    s = sub.add_parser("synth", help="render a synthetic multi-camera take from a TRC motion")
    what = s.add_mutually_exclusive_group(required=True)
    what.add_argument("--motion",
                      help="TRC clip (body keypoint names; Z-up or Y-up: --motion-up), or a shipped clip: walk, kick")  # fmt: skip
    what.add_argument("--mesh",
                      help="a realistic body instead of our cones: a mesh motion .npz (docs/formats.md), "
                           "or a shipped one: walk_female_shirt, kick_tall_thin")  # fmt: skip
    s.add_argument("--out", required=True, help="take folder to write")
    _up_flag(s, "--motion-up", "the --motion TRC")
    s.add_argument("--cameras", type=int, default=6,
                   help="ring of N >= 2 cameras (default 6; tracker track needs two views)")  # fmt: skip
    s.add_argument("--size", type=parse_size, default=(640, 480), help="image size, e.g. 640x480")
    s.add_argument("--rig", default=None, help="calibration TOML instead of a ring")
    s.add_argument("--frames", type=int, default=None, help="number of frames (after looping)")
    s.add_argument("--loop", type=int, default=1,
                   help="repeat a looping clip N times, in place: each repeat's drift of the pelvis is "
                        "removed, so the subject stays inside the ring (feet slide a little)")  # fmt: skip
    s.add_argument("--carry-root", action="store_true",
                   help="with --loop: carry the pelvis forward instead (the subject walks on, out of the ring)")  # fmt: skip
    s.add_argument("--seed", type=int, default=0, help="seed of the scene and the noise (default 0)")
    s.add_argument("--noise", type=float, default=3.0, help="sensor noise sigma, grey levels")
    s.add_argument("--clutter", type=int, default=0, help="random shapes in the background")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--json", action="store_true", help="print the take's description as JSON")
    s.set_defaults(func=cmd_synth)

    s = sub.add_parser("track", help="track a take folder")
    s.add_argument("take", help="take folder")
    start = s.add_mutually_exclusive_group()  # one first pose: a TRC or a q.csv
    start.add_argument("--init", default=None, action="append",
                       help="TRC whose first frame initialises the pose (IK); default: the automatic start, "
                            "2-D keypoints detected in the first frames and triangulated (extra video). "
                            "With --max-people N: once per person, numbering them (blank rows where the "
                            "person is absent)")  # fmt: skip
    start.add_argument("--init-q", default=None, help="q.csv whose first row is the initial configuration")
    _up_flag(s, "--init-up", "the --init TRC")
    s.add_argument("--max-people", type=int, default=1, metavar="N",
                   help="track up to N people, one body each, occluding each other (default 1: one person); "
                        "N > 1 writes OUT/person_00, person_01, ... and OUT/people.json (docs/formats.md); "
                        "without --init the people are detected in the images (extra video)")  # fmt: skip
    s.add_argument("--no-scale", action="store_true", help="keep the model's segment lengths")
    s.add_argument("--urdf", default=None, help="body URDF (default: the shipped humanoid)")
    s.add_argument("--body", default=None,
                   help="the subject's calibrated URDF (tracker calibrate): used as is, not scaled or calibrated")  # fmt: skip
    s.add_argument("--calibrate", action="store_true",
                   help="use the calibrated shape whatever it gains (by default the subject's shape is fitted "
                        "first and used when it removes 10%% or more of the silhouettes' cost)")  # fmt: skip
    s.add_argument("--no-calibrate", action="store_true",
                   help="no shape calibration (the default or --urdf body, scaled by --init)")  # fmt: skip
    s.add_argument("--out", required=True, help="result folder")
    s.add_argument("--frames", type=int, default=None, help="track only the first N frames")
    s.add_argument("--cameras", type=_camera_list, default=None, metavar="A,B,...", dest="camera_subset",
                   help="track with these cameras of the calibration only, e.g. to leave out a "
                        "broken one (default: all)")  # fmt: skip
    _camera_map_arg(s)
    s.add_argument("--subject-near", type=_point, default=None, metavar="X,Y,Z",
                   help="without --init: track the person nearest this world point (metres, the "
                        "calibration's frame) in the first frame (default: nearest where the cameras aim)")  # fmt: skip
    s.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="the take's frame rate, for the results' times (default: take.json's, else "
                        "the videos' own; image folders without either: 30, with a warning)")  # fmt: skip
    s.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted run in --out from its last complete frame (same result as an unbroken "
        "run, the segmenter's too: it redoes up to 50 frames of detections first); a folder whose files are "
        "broken or disagree is refused, naming the file and line",
    )
    s.add_argument("--force", action="store_true",
                   help="start again in --out: first remove what an earlier run left there (its results, "
                        "keypoints2d.csv, eval's tracking.png, export's default files); other files stay")  # fmt: skip
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--json", action="store_true", help="print summary.json instead of the short report")
    _solver_args(s)
    s.set_defaults(func=cmd_track)

    s = sub.add_parser(
        "calibrate", help="fit the subject's cone radii and segment lengths to a take's silhouettes"
    )
    s.add_argument("take", help="take folder")
    s.add_argument("--out", required=True, help="the calibrated URDF to write (tracker track --body)")
    start = s.add_mutually_exclusive_group()  # one first pose: a TRC or a q.csv
    start.add_argument(
        "--init", default=None, help="TRC of the take: start pose, scaling and the frames' poses (IK)"
    )
    start.add_argument("--init-q", default=None, help="q.csv whose first row is the pose of frame 0")
    _up_flag(s, "--init-up", "the --init TRC")
    s.add_argument("--cameras", type=_camera_list, default=None, metavar="A,B,...", dest="camera_subset",
                   help="calibrate with these cameras of the calibration only (default: all)")  # fmt: skip
    s.add_argument("--subject-near", type=_point, default=None, metavar="X,Y,Z",
                   help="without --init: the person nearest this world point, metres (as tracker track's)")  # fmt: skip
    s.add_argument("--no-scale", action="store_true", help="keep the model's segment lengths at the start")
    s.add_argument("--urdf", default=None, help="start body URDF (default: the shipped humanoid)")
    s.add_argument(
        "--frames", default=None, help="comma-separated frame indices (default: ~10 varied postures)"
    )
    s.add_argument("--json", action="store_true", help="print the whole report as JSON")
    _camera_map_arg(s)
    _solver_args(s)
    s.set_defaults(func=cmd_calibrate)
    s = sub.add_parser("batch", help="track every take folder under ROOT in parallel on Dask (extra batch)")
    s.add_argument("root", help="folder holding the take folders (docs/batch.md)")
    s.add_argument("--out", required=True, help="results folder: OUT/<take>/ and OUT/batch.csv")
    s.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing Dask scheduler (tcp://host:8786, or a scheduler file); "
                        "default: a LocalCluster with one worker per core")  # fmt: skip
    s.add_argument("--n-workers", type=int, default=None, help="LocalCluster workers (default: one per core)")
    s.add_argument("--init", default=None, metavar="NAME",
                   help="the start TRC's file name in each take folder, e.g. truth.trc (default init.trc); "
                        "a take without it: the automatic start, said per take")  # fmt: skip
    _up_flag(s, "--init-up", "each take's start TRC (--init)")
    s.add_argument("--frames", type=int, default=None, help="track only the first N frames of each take")
    s.add_argument("--chunk", type=int, default=None, metavar="N",
                   help="track takes longer than N frames in chunks of N, in parallel, stitched (video takes: frames decoded to PNG)")  # fmt: skip
    s.add_argument(
        "--overlap", type=int, default=None, help="frames each chunk tracks into the next (default 10)"
    )
    s.add_argument("--quiet", action="store_true", help="no progress bars")
    _camera_map_arg(s)
    _solver_args(s)
    s.set_defaults(func=cmd_batch, workers=1)  # one take per core: one evidence thread (docs/batch.md)

    s = sub.add_parser("eval", help="compare a result with ground truth")
    s.add_argument("result", help="result folder")
    s.add_argument("--truth", required=True, help="true keypoints TRC")
    s.add_argument(
        "--truth-q", default=None, help="true joint parameters CSV (default: truth_q.csv beside --truth)"
    )
    _up_flag(s, "--truth-up", "the --truth TRC")
    s.add_argument("--floor", dest="floor", action="store_true", default=None,
                   help="also fit our body by IK onto the truth: the error floor of its joint definitions "
                        "(default: when there is no truth_q.csv, i.e. the truth is not our body's)")  # fmt: skip
    s.add_argument("--no-floor", dest="floor", action="store_false", help="do not compute the floor")
    s.add_argument("--no-plots", dest="plots", action="store_false", help="do not write the PNG plots")
    s.set_defaults(func=cmd_eval)

    s = sub.add_parser("export", help="write the tracked motion as " + ", ".join(EXPORT_FORMATS) + " (listed below)",
                       epilog=EXPORTS_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    s.add_argument("result", help="result folder")
    s.add_argument("--format", choices=list(EXPORT_FORMATS), required=True,
                   help="the file format, one of the exports below")  # fmt: skip
    s.add_argument(
        "--out",
        default=None,
        help="file to write (default in result/: motion.bvh, motion.mot, body.osim, markers.trc|c3d)",
    )
    s.add_argument("--units", choices=["cm", "m"], default="cm",
                   help="BVH offsets and positions: centimetres (default; Blender: import scale 0.01) or metres")  # fmt: skip
    s.add_argument("--rest", choices=["tpose", "zero"], default="tpose",
                   help="BVH rest pose: T-pose (default, for retargeting) or the body's neutral pose")  # fmt: skip
    s.add_argument("--no-pad", dest="pad", action="store_false",
                   help="BVH: no always-zero channels (Blender's importer needs 3 per rotating joint)")  # fmt: skip
    s.add_argument("--up", choices=["y", "z"], default=None,
                   help="up axis of BVH, TRC (default y: Pose2Sim's (X, Y, Z) = our (y, z, x)) and C3D (default z)")  # fmt: skip
    s.set_defaults(func=cmd_export)

    from tracker.cli.cameras import add_cameras_parser

    add_cameras_parser(sub)

    try:
        from viz.cli import add_commands
    except ImportError:
        pass
    else:
        add_commands(sub)
    return p
