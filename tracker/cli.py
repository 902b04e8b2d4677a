"""The ``tracker`` command line.

    tracker demo                                   synthesise a take, track it, evaluate
    tracker body [--urdf FILE]                     print the body model's summary
    tracker synth --motion walk --out take/        render a synthetic take (a shipped clip or a TRC)
    tracker track take/ --init init.trc --out result/
    tracker batch sessions/ --out results/         every take under sessions/, on Dask (extra batch)
    tracker eval result/ --truth take/truth.trc
    tracker export result/ --format bvh|mot|osim|trc|c3d  BVH, OpenSim, markers
    tracker view / overlay                         (optional extra ``viz``)

Errors on bad input print one line naming the file, field or option and exit with status 2;
warnings print as ``warning: ...``. Defaults of the tracking options are read from the option
classes (SolverOptions, TrackerOptions, RunOptions), never retyped here.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from pathlib import Path

from tracker.argtypes import parse_size
from tracker.errors import OptionError, TrackerError


class Progress:
    """A progress bar (tqdm, on a terminal only) with the RMS chamfer distance and flags."""

    def __init__(self, label: str, enabled: bool = True):
        self.label = label
        self.enabled = enabled
        self.n = 0
        self._bar = None

    def __call__(self, outcome, total: int) -> None:
        from tracker.progress import progress_bar

        self.n += 1
        done = min(outcome.frame + 1, total)
        if self._bar is None:
            self._bar = progress_bar(self.label, total, self.enabled)
        rms = outcome.fit.rms_px if outcome.fit else float("nan")
        flag = f" [{'|'.join(outcome.flags)}]" if outcome.flags else ""
        self._bar.set_postfix_str(f"RMS {rms:4.2f} px{flag}", refresh=False)
        self._bar.update(done - self._bar.n)
        if done >= total:
            self._bar.close()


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
    from tracker.run import RunOptions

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
    g.add_argument("--prediction", choices=["velocity", "previous"], default=to.prediction,
                   help="constant velocity or the previous pose (default %(default)s)")  # fmt: skip
    g.add_argument("--no-limb-search", action="store_true",
                   help="do not search for lost limbs by silhouette agreement (tracker.limbs)")  # fmt: skip
    g.add_argument("--paper-chamfer", action="store_true",
                   help="the paper's chamfer map D = DT(not S) + DT(not E) instead of the sub-pixel signed one")  # fmt: skip
    g.add_argument("--ignore-masks", action="store_true", help="background subtraction even if masks/ exist")
    from tracker.run import SILHOUETTE_SOURCES

    g.add_argument("--silhouettes", choices=SILHOUETTE_SOURCES, default=run.silhouettes,
                   help="silhouette source: the take's masks/, its empty-scene background/, a learned "
                        "person segmenter (extra video), the take's own temporal median, or auto: the "
                        "first available in that order (default %(default)s)")  # fmt: skip
    g.add_argument("--no-keypoints", action="store_true",
                   help="leave the segmenter's 2-D keypoints out of the fit (chamfer term only)")  # fmt: skip
    g.add_argument("--workers", type=int, default=run.workers,
                   help="threads building the cameras' evidence (default %(default)s)")  # fmt: skip
    g.add_argument("--look-ahead", choices=["off", "thread", "process"], default="off",
                   help="build frame i + 1's evidence beside frame i's fit, in a thread or in a separate "
                        "process (masks or background subtraction; the same results; default %(default)s)")  # fmt: skip
    g.add_argument("--fast-distances", action="store_true",
                   help="OpenCV's 5x5 chamfer mask for the distance maps (within 2%% of the exact "
                        "Euclidean ones, about half their cost)")  # fmt: skip
    g.add_argument("--image-scale", default=run.image_scale, type=_image_scale,
                   help="process images at this fraction of their size, or 'auto': at most 600 rows, "
                        "e.g. 1920x1080 -> 960x540 (default %(default)s)")  # fmt: skip


def _camera_list(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if len(names) < 2:
        raise argparse.ArgumentTypeError(f"two or more camera names separated by commas, got {text!r}")
    return names


def _point(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"three numbers x,y,z in metres, got {text!r}")
    return values


def _run_options(args):
    from tracker.evidence.builder import EvidenceOptions
    from tracker.run import RunOptions
    from tracker.solver import SolverOptions
    from tracker.tracking import TrackerOptions

    solver = SolverOptions(
        method=args.method,
        max_iter=args.max_iter,
        sliding=not args.no_sliding,
        samples_per_line=args.samples,
        loss=args.loss,
        loss_scale=args.loss_scale,
        prior=args.prior,
        keypoints=not args.no_keypoints,
    )
    tracker = TrackerOptions(solver=solver, prediction=args.prediction)
    if args.no_limb_search:
        tracker = TrackerOptions(solver=solver, prediction=args.prediction, limbs=None)
    return RunOptions(
        tracker=tracker,
        evidence=EvidenceOptions(subpixel=not args.paper_chamfer, exact_distances=not args.fast_distances),
        scale=not (getattr(args, "no_scale", False) or getattr(args, "body", None)),
        use_masks=not args.ignore_masks,
        workers=args.workers,
        look_ahead=args.look_ahead == "thread",
        evidence_process=args.look_ahead == "process",
        image_scale=args.image_scale,
        silhouettes=args.silhouettes,
        rate=getattr(args, "rate", None),
        calibrate=_calibrate_setting(args),
        cameras=getattr(args, "camera_subset", None),
        subject_near=getattr(args, "subject_near", None),
    )


def _calibrate_setting(args) -> str:
    """RunOptions.calibrate from --body / --calibrate / --no-calibrate (a given body is used as is)."""
    from tracker.run import RunOptions

    if getattr(args, "body", None) or getattr(args, "no_calibrate", False):
        return "off"
    return "on" if getattr(args, "calibrate", False) else RunOptions().calibrate


def cmd_body(args) -> int:
    from tracker.body import Body

    print(Body.from_urdf(args.urdf).summary())
    return 0


def cmd_synth(args) -> int:
    from tracker.synth.clip import shipped_clip, synthesise_take

    info = synthesise_take(
        shipped_clip(args.motion),
        args.out,
        cameras=args.cameras,
        size=args.size,
        rig_path=args.rig,
        frames=args.frames,
        loop=args.loop,
        seed=args.seed,
        noise=args.noise,
        clutter=args.clutter,
        progress=not args.quiet,
    )
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    ik = info["ik_mean_residual_mm"]
    print(f"synth: wrote {info['frames']} frames at {info['rate']:g} Hz from {len(info['cameras'])} cameras "
          f"({', '.join(info['cameras'])}) into {info['take']}; the motion was fitted to the body "
          f"within {ik['mean']:.1f} mm on average (max {ik['max']:.1f} mm)")  # fmt: skip
    take = Path(info["take"])
    print(f"next: tracker track {take} --init {take / 'truth.trc'} --out result/")
    return 0


def _track_report(summary: dict, out: Path, take: Path) -> list[str]:
    """A few lines saying what a run did (summary.json holds the numbers)."""
    from tracker.tracking import FAILURE_FLAGS

    counts = summary.get("flag_counts", {})
    failures = ", ".join(f"{k} {v}" for k, v in counts.items() if k in FAILURE_FLAGS)
    notes = ", ".join(f"{k} {v}" for k, v in counts.items() if k not in FAILURE_FLAGS)
    lines = [
        f"track: {summary['frames']} frames at {summary['fps']:.1f} fps, median "
        f"{summary['median_iterations']:g} iterations per frame, RMS chamfer {summary['rms_px_mean']:.2f} px "
        "(mean distance of the model's contours to the image's edges; about 1 px is a good fit)",
        f"track: flagged frames {summary['flagged_frames']} (frames the checks doubt"
        + (f": {failures})" if failures else ")")
        + (f"; notes (not failures), in frames: {notes}" if notes else ""),
        f"track: results in {out} (q.csv, keypoints.trc, frames.csv, summary.json, run.json, body.urdf, "
        "calibration.toml)",
        f"next: tracker overlay {out} --frame 0 --sheet sheet.png (the fit drawn on every view)"
        + (f", tracker eval {out} --truth {take / 'truth.trc'}" if (take / "truth.trc").is_file() else ""),
    ]
    return lines


def cmd_track(args) -> int:
    from tracker.body import Body
    from tracker.run import track_take

    out = Path(args.out)
    if not args.resume and not args.force and (out / "q.csv").is_file():
        raise TrackerError(
            f"{out} already holds a result (q.csv): --resume continues it, --force overwrites it, "
            "or give another --out"
        )
    summary = track_take(
        args.take,
        args.out,
        init_trc=args.init,
        init_q=args.init_q,
        body=Body.from_urdf(args.body or args.urdf) if (args.body or args.urdf) else None,
        options=_run_options(args),
        frames=args.frames,
        resume=args.resume,
        progress=Progress("track", not args.quiet),
    )
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print("\n".join(_track_report(summary, out, Path(args.take))))
    return 0


def cmd_calibrate(args) -> int:
    from tracker.calibrate_take import calibrate_take
    from tracker.run import calibration_start

    options = _run_options(args)
    frames = [int(f) for f in args.frames.split(",")] if args.frames else None
    body, q0, source = calibration_start(
        args.take, options, init_trc=args.init, init_q=args.init_q, urdf=args.urdf
    )
    cal = calibrate_take(args.take, body, q0, options, source, init_trc=args.init, frames=frames)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(cal.result.body.description.xml)
    rep = cal.report
    if args.json:
        print(json.dumps(rep, indent=2))
    else:
        before, after = (sum(rep[k]) / len(rep[k]) for k in ("disagreement_before", "disagreement_after"))
        print(f"calibrate: {len(rep['frames'])} frames ({', '.join(map(str, rep['frames']))}), "
              f"{rep['iterations']} iterations, {rep.get('seconds_total', rep['seconds']):.1f} s")  # fmt: skip
        print(f"calibrate: silhouette disagreement {100 * before:.1f}% -> {100 * after:.1f}%")
        changed = [f"{k} {v:.3f}" for k, v in rep["factors"].items() if abs(v - 1) >= 0.02]
        print("calibrate: factors vs the start body: " + (", ".join(changed) or "none beyond 2%"))
        print(f"calibrate: wrote {out}; next: tracker track {args.take} --body {out} --out result/")
    return 0


#: One line per figure of the evaluation: what it is and what is good.
LEGEND = (
    "MPJPE: mean distance between the tracked and the true 3-D joint centres; a few mm is good, "
    "a frame over 30 mm is lost.",
    "RMS chamfer: mean distance, in pixels, of the model's predicted contours to the image's edges; "
    "about 1 px is a good fit.",
    "silhouettes: share of the person's silhouette the model covers wrongly or misses; under 1% "
    "is good, over 3% (less on small images) makes the tracker search for a lost limb.",
)


def _next_line(result: Path) -> str:
    return (f"next: tracker overlay {result} --frame 0 --sheet sheet.png (the fit drawn on every view), "
            f"tracker view {result} --html viewer.html (3-D)")  # fmt: skip


def cmd_eval(args) -> int:
    from tracker.evaluation import evaluate_run
    from tracker.io.qcsv import read_q_csv
    from tracker.io.results import read_results
    from tracker.io.trc import read_trc

    results = read_results(args.result)
    truth_q = read_q_csv(args.truth_q) if args.truth_q else None
    if truth_q is None:
        guess = Path(args.truth).with_name("truth_q.csv")
        truth_q = read_q_csv(guess) if guess.is_file() else None
    ev = evaluate_run(results, read_trc(args.truth), truth_q)
    print(ev.table())
    print("\n".join(LEGEND))
    if args.plots:
        try:
            from viz.plots import plot_run

            paths = plot_run(results, ev, Path(args.result))
        except ImportError:
            print('eval: plots skipped: they need matplotlib (pip install -e ".[viz]"); '
                  "--no-plots hides this line", file=sys.stderr)  # fmt: skip
        else:
            for path in paths:
                print(f"wrote {path}")
    print(_next_line(Path(args.result)))
    return 0


def _folder_mb(path: Path) -> float:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) / 1e6


def cmd_demo(args) -> int:
    from tracker.evaluation import evaluate_run
    from tracker.io.qcsv import read_q_csv
    from tracker.io.results import read_results
    from tracker.io.trc import read_trc
    from tracker.run import track_take
    from tracker.synth.clip import shipped_clip, synthesise_take

    say = (lambda *a: None) if args.quiet else print
    out = Path(args.out)
    take, result = out / "take", out / "result"
    if args.cameras < 2:
        raise OptionError("cameras", "an integer >= 2 (tracking needs two views at least)", args.cameras)
    t0 = time.perf_counter()
    clip = shipped_clip(args.clip)
    say(f"demo: writing the take and the result into {out.resolve()} (--out to change)")
    say(f"demo: synthesising a {args.cameras}-camera take of {clip.name} ({args.size[0]}x{args.size[1]}) ...")
    synthesise_take(clip, take, cameras=args.cameras, size=args.size, frames=args.frames, seed=0,
                    progress=not args.quiet)  # fmt: skip
    t1 = time.perf_counter()
    say(f"demo: tracking from the first frame's keypoints (IK on {take / 'truth.trc'}) ...")
    summary = track_take(take, result, init_trc=take / "truth.trc", options=_run_options(args),
                         progress=Progress("track", not args.quiet))  # fmt: skip
    t2 = time.perf_counter()
    ev = evaluate_run(read_results(result), read_trc(take / "truth.trc"), read_q_csv(take / "truth_q.csv"))
    print(ev.table())
    if args.quiet:
        return 0
    print("\n".join(LEGEND))
    print(f"demo: synthesis {t1 - t0:.1f} s, tracking {t2 - t1:.1f} s ({summary['fps']:.1f} fps); "
          f"results in {result}; {out} holds {_folder_mb(out):.0f} MB (delete it when done)")  # fmt: skip
    print(_next_line(result))
    return 0


def cmd_batch(args) -> int:
    from tracker.batch import batch_report_lines, run_batch

    report = run_batch(args.root, args.out, options=_run_options(args), frames=args.frames,
                       scheduler=args.scheduler, n_workers=args.n_workers, chunk=args.chunk,
                       overlap=args.overlap, progress=not args.quiet)  # fmt: skip
    print("\n".join(batch_report_lines(report, Path(args.out))))
    return 1 if report.count("failed") else 0


def cmd_export(args) -> int:
    from tracker.io.export import export_result

    out = export_result(
        args.result, args.format, args.out, units=args.units, up=args.up, rest=args.rest, pad=args.pad
    )
    print(f"wrote {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="tracker", description="Markerless multi-camera tracking from extremal contours"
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
    _solver_args(s)
    s.add_argument("--use-masks", dest="ignore_masks", action="store_false",
                   help="use the rendered masks instead of background subtraction")  # fmt: skip
    s.set_defaults(func=cmd_demo, ignore_masks=True)

    s = sub.add_parser("body", help="print the body model's summary")
    s.add_argument("--urdf", default=None, help="URDF file (default: the shipped humanoid)")
    s.set_defaults(func=cmd_body)

    s = sub.add_parser("synth", help="render a synthetic multi-camera take from a TRC motion")
    s.add_argument("--motion", required=True,
                   help="TRC clip (Z-up, body keypoint names), or a shipped clip: walk, kick")  # fmt: skip
    s.add_argument("--out", required=True, help="take folder to write")
    s.add_argument("--cameras", type=int, default=6, help="ring of N cameras (default 6)")
    s.add_argument("--size", type=parse_size, default=(640, 480), help="image size, e.g. 640x480")
    s.add_argument("--rig", default=None, help="calibration TOML instead of a ring")
    s.add_argument("--frames", type=int, default=None, help="number of frames (after looping)")
    s.add_argument(
        "--loop", type=int, default=1, help="repeat a looping clip N times, carrying the root forward"
    )
    s.add_argument("--seed", type=int, default=0, help="seed of the scene and the noise (default 0)")
    s.add_argument("--noise", type=float, default=3.0, help="sensor noise sigma, grey levels")
    s.add_argument("--clutter", type=int, default=0, help="random shapes in the background")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--json", action="store_true", help="print the take's description as JSON")
    s.set_defaults(func=cmd_synth)

    s = sub.add_parser("track", help="track a take folder")
    s.add_argument("take", help="take folder")
    s.add_argument("--init", default=None,
                   help="TRC whose first frame initialises the pose (IK); default: the automatic start, "
                        "2-D keypoints detected in the first frames and triangulated (extra video)")  # fmt: skip
    s.add_argument("--init-q", default=None, help="q.csv whose first row is the initial configuration")
    s.add_argument("--no-scale", action="store_true", help="keep the model's segment lengths")
    s.add_argument("--urdf", default=None, help="body URDF (default: the shipped humanoid)")
    s.add_argument("--body", default=None,
                   help="the subject's calibrated URDF (tracker calibrate): used as is, not scaled or calibrated")  # fmt: skip
    s.add_argument("--calibrate", action="store_true",
                   help="fit the subject's radii and lengths (tracker calibrate) before tracking; by default only "
                        "with the automatic start (no --init, no --init-q)")  # fmt: skip
    s.add_argument("--no-calibrate", action="store_true",
                   help="no shape calibration, not even with the automatic start")  # fmt: skip
    s.add_argument("--out", required=True, help="result folder")
    s.add_argument("--frames", type=int, default=None, help="track only the first N frames")
    s.add_argument("--cameras", type=_camera_list, default=None, metavar="A,B,...", dest="camera_subset",
                   help="track with these cameras of the calibration only, e.g. to leave out a "
                        "broken one (default: all)")  # fmt: skip
    s.add_argument("--subject-near", type=_point, default=None, metavar="X,Y,Z",
                   help="without --init: track the person nearest this world point (metres, the "
                        "calibration's frame) in the first frame (default: nearest where the cameras aim)")  # fmt: skip
    s.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="the take's frame rate, for the results' times (default: take.json's, else "
                        "the videos' own; image folders without either: 30, with a warning)")  # fmt: skip
    s.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted run in --out from its last complete frame (same result as an unbroken run)",
    )
    s.add_argument("--force", action="store_true", help="overwrite a result already in --out")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--json", action="store_true", help="print summary.json instead of the short report")
    _solver_args(s)
    s.set_defaults(func=cmd_track)

    s = sub.add_parser(
        "calibrate", help="fit the subject's cone radii and segment lengths to a take's silhouettes"
    )
    s.add_argument("take", help="take folder")
    s.add_argument("--out", required=True, help="the calibrated URDF to write (tracker track --body)")
    s.add_argument(
        "--init", default=None, help="TRC of the take: start pose, scaling and the frames' poses (IK)"
    )
    s.add_argument("--init-q", default=None, help="q.csv whose first row is the pose of frame 0")
    s.add_argument("--no-scale", action="store_true", help="keep the model's segment lengths at the start")
    s.add_argument("--urdf", default=None, help="start body URDF (default: the shipped humanoid)")
    s.add_argument(
        "--frames", default=None, help="comma-separated frame indices (default: ~10 varied postures)"
    )
    s.add_argument("--json", action="store_true", help="print the whole report as JSON")
    _solver_args(s)
    s.set_defaults(func=cmd_calibrate)
    s = sub.add_parser("batch", help="track every take folder under ROOT in parallel on Dask (extra batch)")
    s.add_argument("root", help="folder holding the take folders (docs/batch.md)")
    s.add_argument("--out", required=True, help="results folder: OUT/<take>/ and OUT/batch.csv")
    s.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing Dask scheduler (tcp://host:8786, or a scheduler file); "
                        "default: a LocalCluster with one worker per core")  # fmt: skip
    s.add_argument("--n-workers", type=int, default=None, help="LocalCluster workers (default: one per core)")
    s.add_argument("--frames", type=int, default=None, help="track only the first N frames of each take")
    s.add_argument("--chunk", type=int, default=None, metavar="N",
                   help="track takes longer than N frames in chunks of N, in parallel, stitched (video takes: frames decoded to PNG)")  # fmt: skip
    s.add_argument(
        "--overlap", type=int, default=None, help="frames each chunk tracks into the next (default 10)"
    )
    s.add_argument("--quiet", action="store_true", help="no progress bars")
    _solver_args(s)
    s.set_defaults(func=cmd_batch, workers=1)  # one take per core: one evidence thread (docs/batch.md)

    s = sub.add_parser("eval", help="compare a result with ground truth")
    s.add_argument("result", help="result folder")
    s.add_argument("--truth", required=True, help="true keypoints TRC")
    s.add_argument(
        "--truth-q", default=None, help="true joint parameters CSV (default: truth_q.csv beside --truth)"
    )
    s.add_argument("--no-plots", dest="plots", action="store_false", help="do not write the PNG plots")
    s.set_defaults(func=cmd_eval)

    s = sub.add_parser("export", help="write the tracked motion as BVH (animation) or for OpenSim")
    s.add_argument("result", help="result folder")
    s.add_argument("--format", choices=["bvh", "mot", "osim", "trc", "c3d"], required=True,
                   help="bvh: animation for Blender/MotionBuilder; osim: the body as an OpenSim model; "
                        "mot: its coordinates (loads onto the osim model); trc, c3d: markers (Pose2Sim's Head)")  # fmt: skip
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

    try:
        from viz.cli import add_commands
    except ImportError:
        pass
    else:
        add_commands(sub)
    return p


#: Command-line spelling of the option fields the CLI sets, for error messages.
OPTION_FLAGS = {
    "SolverOptions.method": "--method",
    "SolverOptions.max_iter": "--max-iter",
    "SolverOptions.samples_per_line": "--samples",
    "SolverOptions.loss": "--loss",
    "SolverOptions.loss_scale": "--loss-scale",
    "SolverOptions.prior": "--prior",
    "TrackerOptions.prediction": "--prediction",
    "RunOptions.workers": "--workers",
    "SynthOptions.noise_sigma": "--noise",
    "SynthOptions.clutter": "--clutter",
    "SynthOptions.seed": "--seed",
    "frames": "--frames",
    "cameras": "--cameras",
    "loop": "--loop",
}


def _format_warning(message, category, filename, lineno, line=None) -> str:
    """Warnings as one ``warning: ...`` line (no source file, no echoed code)."""
    return f"warning: {message}\n"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    formatwarning = warnings.formatwarning
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            # formatting, not showing: whoever records warnings (pytest.warns) still sees them
            warnings.formatwarning = _format_warning
            return int(args.func(args) or 0)
    except OptionError as exc:
        flag = OPTION_FLAGS.get(exc.option, exc.option)
        print(
            f"tracker {args.command}: error: {flag} must be {exc.expected}, got {exc.got!r}", file=sys.stderr
        )
        return 2
    except TrackerError as exc:
        print(f"tracker {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file the command writes or reads outside the typed checks
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"tracker {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"tracker {args.command}: interrupted (outputs so far are complete)", file=sys.stderr)
        return 130
    finally:
        warnings.formatwarning = formatwarning


if __name__ == "__main__":
    sys.exit(main())
