"""The ``tracker`` command line.

    tracker demo                                   synthesise a take, track it, evaluate
    tracker body [--urdf FILE]                     print the body model's summary
    tracker synth --motion walk.trc --out take/    render a synthetic take from a TRC clip
    tracker track take/ --init init.trc --out result/
    tracker eval result/ --truth take/truth.trc
    tracker export result/ --format bvh|mot        BVH animation or OpenSim joint angles
    tracker view / overlay                         (optional extra ``viz``)

Errors on bad input print one line naming the file or field and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

from tracker.argtypes import parse_size
from tracker.errors import TrackerError


class Progress:
    """A one-line progress bar on stderr with live fps and RMS chamfer distance."""

    def __init__(self, label: str, enabled: bool = True):
        self.label = label
        self.enabled = enabled and sys.stderr.isatty() or enabled == "always"
        self.t0 = time.perf_counter()
        self.n = 0

    def __call__(self, outcome, total: int) -> None:
        self.n += 1
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.t0
        fps = self.n / elapsed if elapsed > 0 else 0.0
        done = min(outcome.frame + 1, total)
        bar = "#" * int(30 * done / max(total, 1))
        rms = outcome.fit.rms_px if outcome.fit else float("nan")
        flag = f" [{'|'.join(outcome.flags)}]" if outcome.flags else ""
        sys.stderr.write(
            f"\r{self.label} [{bar:<30}] {done}/{total} {fps:5.1f} fps  RMS {rms:4.2f} px{flag}   "
        )
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()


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
    g = p.add_argument_group("solver")
    g.add_argument("--method", choices=["lm", "gn"], default="lm", help="Levenberg-Marquardt or Gauss-Newton")
    g.add_argument("--max-iter", type=int, default=10, help="iterations per frame (default 10)")
    g.add_argument("--no-sliding", action="store_true", help="drop the contour-generator sliding term B")
    g.add_argument("--samples", type=int, default=12, help="contour points per generator line")
    g.add_argument("--loss", choices=["huber", "truncated", "l2"], default="huber")
    g.add_argument("--loss-scale", type=float, default=3.0, help="Huber delta / truncation, px")
    g.add_argument("--prior", type=float, default=10.0, help="weight of the prior toward the prediction")
    g.add_argument("--prediction", choices=["velocity", "previous"], default="velocity")
    g.add_argument("--no-limb-search", action="store_true",
                   help="do not search for lost limbs by silhouette agreement (tracker.limbs)")  # fmt: skip
    g.add_argument("--paper-chamfer", action="store_true",
                   help="the paper's chamfer map D = DT(not S) + DT(not E) instead of the sub-pixel signed one")  # fmt: skip
    g.add_argument("--ignore-masks", action="store_true", help="background subtraction even if masks/ exist")
    g.add_argument("--workers", type=int, default=2, help="threads building the cameras' evidence")
    g.add_argument("--image-scale", default="auto", type=_image_scale,
                   help="process images at this fraction of their size, or 'auto' (default): "
                        "at most 600 rows, e.g. 1920x1080 -> 960x540")  # fmt: skip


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
    )
    tracker = TrackerOptions(solver=solver, prediction=args.prediction)
    if args.no_limb_search:
        tracker = TrackerOptions(solver=solver, prediction=args.prediction, limbs=None)
    return RunOptions(
        tracker=tracker,
        evidence=EvidenceOptions(subpixel=not args.paper_chamfer),
        scale=not getattr(args, "no_scale", False),
        use_masks=not args.ignore_masks,
        workers=args.workers,
        image_scale=args.image_scale,
    )


def cmd_body(args) -> int:
    from tracker.body import Body

    print(Body.from_urdf(args.urdf).summary())
    return 0


def cmd_synth(args) -> int:
    from tracker.synth.clip import synthesise_take

    info = synthesise_take(
        args.motion,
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
    print(json.dumps(info, indent=2))
    return 0


def cmd_track(args) -> int:
    from tracker.body import Body
    from tracker.run import track_take

    if not args.resume and args.init is None and args.init_q is None:
        raise TrackerError("track: give --init TRC or --init-q CSV (or --resume)")
    summary = track_take(
        args.take,
        args.out,
        init_trc=args.init,
        init_q=args.init_q,
        body=Body.from_urdf(args.urdf) if args.urdf else None,
        options=_run_options(args),
        frames=args.frames,
        resume=args.resume,
        progress=Progress("track", not args.quiet),
    )
    print(json.dumps(summary, indent=2))
    return 0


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
    if args.plots:
        try:
            from viz.plots import plot_run
        except ImportError as exc:
            print(f"plots skipped: {exc} (pip install 'tracker[viz]')", file=sys.stderr)
        else:
            for path in plot_run(results, ev, Path(args.result)):
                print(f"wrote {path}")
    return 0


def cmd_demo(args) -> int:
    from tracker.evaluation import evaluate_run
    from tracker.io.qcsv import read_q_csv
    from tracker.io.results import read_results
    from tracker.io.trc import read_trc
    from tracker.run import track_take
    from tracker.synth.clip import shipped_clip, synthesise_take

    out = Path(args.out)
    take, result = out / "take", out / "result"
    t0 = time.perf_counter()
    clip = shipped_clip(args.clip)
    print(
        f"demo: synthesising a {args.cameras}-camera take of {clip.name} ({args.size[0]}x{args.size[1]}) ..."
    )
    synthesise_take(clip, take, cameras=args.cameras, size=args.size, frames=args.frames, seed=0,
                    progress=not args.quiet)  # fmt: skip
    t1 = time.perf_counter()
    print(f"demo: tracking from the first frame's keypoints (IK on {take / 'truth.trc'}) ...")
    summary = track_take(take, result, init_trc=take / "truth.trc", options=_run_options(args),
                         progress=Progress("track", not args.quiet))  # fmt: skip
    t2 = time.perf_counter()
    ev = evaluate_run(read_results(result), read_trc(take / "truth.trc"), read_q_csv(take / "truth_q.csv"))
    print(ev.table())
    print(f"demo: synthesis {t1 - t0:.1f} s, tracking {t2 - t1:.1f} s ({summary['fps']:.1f} fps); "
          f"results in {result}")  # fmt: skip
    return 0


def cmd_export(args) -> int:
    from tracker.io.export import export_result

    print(f"wrote {export_result(args.result, args.format, args.out, units=args.units, up=args.up)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="tracker", description="Markerless multi-camera tracking from extremal contours"
    )
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("demo", help="synthesise a take from a shipped clip, track it and evaluate")
    s.add_argument("--clip", default="walk", help="shipped clip: walk or kick (default walk)")
    s.add_argument("--cameras", type=int, default=6)
    s.add_argument("--size", type=parse_size, default=(640, 480))
    s.add_argument("--frames", type=int, default=None, help="frames to use (default: the whole clip)")
    s.add_argument("--out", default="demo_out", help="folder for the take and the result")
    s.add_argument("--quiet", action="store_true")
    _solver_args(s)
    s.add_argument("--use-masks", dest="ignore_masks", action="store_false",
                   help="use the rendered masks instead of background subtraction")  # fmt: skip
    s.set_defaults(func=cmd_demo, ignore_masks=True)

    s = sub.add_parser("body", help="print the body model's summary")
    s.add_argument("--urdf", default=None, help="URDF file (default: the shipped humanoid)")
    s.set_defaults(func=cmd_body)

    s = sub.add_parser("synth", help="render a synthetic multi-camera take from a TRC motion")
    s.add_argument("--motion", required=True, help="TRC clip (Z-up, body keypoint names)")
    s.add_argument("--out", required=True, help="take folder to write")
    s.add_argument("--cameras", type=int, default=6, help="ring of N cameras (default 6)")
    s.add_argument("--size", type=parse_size, default=(640, 480), help="image size, e.g. 640x480")
    s.add_argument("--rig", default=None, help="calibration TOML instead of a ring")
    s.add_argument("--frames", type=int, default=None, help="number of frames (after looping)")
    s.add_argument(
        "--loop", type=int, default=1, help="repeat a looping clip N times, carrying the root forward"
    )
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--noise", type=float, default=3.0, help="sensor noise sigma, grey levels")
    s.add_argument("--clutter", type=int, default=0, help="random shapes in the background")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_synth)

    s = sub.add_parser("track", help="track a take folder")
    s.add_argument("take", help="take folder")
    s.add_argument("--init", default=None, help="TRC whose first frame initialises the pose (IK)")
    s.add_argument("--init-q", default=None, help="q.csv whose first row is the initial configuration")
    s.add_argument("--no-scale", action="store_true", help="keep the model's segment lengths")
    s.add_argument("--urdf", default=None, help="body URDF (default: the shipped humanoid)")
    s.add_argument("--out", required=True, help="result folder")
    s.add_argument("--frames", type=int, default=None, help="track only the first N frames")
    s.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted run in --out from its last complete frame (same result as an unbroken run)",
    )
    s.add_argument("--quiet", action="store_true")
    _solver_args(s)
    s.set_defaults(func=cmd_track)

    s = sub.add_parser("eval", help="compare a result with ground truth")
    s.add_argument("result", help="result folder")
    s.add_argument("--truth", required=True, help="true keypoints TRC")
    s.add_argument(
        "--truth-q", default=None, help="true joint parameters CSV (default: truth_q.csv beside --truth)"
    )
    s.add_argument("--no-plots", dest="plots", action="store_false", help="do not write the PNG plots")
    s.set_defaults(func=cmd_eval)

    s = sub.add_parser("export", help="write the tracked motion as BVH (animation) or OpenSim .mot")
    s.add_argument("result", help="result folder")
    s.add_argument("--format", choices=["bvh", "mot"], required=True)
    s.add_argument("--out", default=None, help="file to write (default result/motion.<format>)")
    s.add_argument("--units", choices=["cm", "m"], default="cm", help="BVH offsets and positions")
    s.add_argument("--up", choices=["y", "z"], default="y", help="BVH up axis")
    s.set_defaults(func=cmd_export)

    try:
        from viz.cli import add_commands
    except ImportError:
        pass
    else:
        add_commands(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            return int(args.func(args) or 0)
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


if __name__ == "__main__":
    sys.exit(main())
