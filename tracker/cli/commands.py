"""What the ``tracker`` commands do: one ``cmd_<name>(args) -> exit status`` per sub-command.

``args`` is the ``argparse.Namespace`` that ``tracker.cli.parser.build_parser`` parses; the
tracking flags become a ``RunOptions`` in ``_run_options``. ``Progress`` is the progress bar of the
tracking commands. The entry point, with the error reporting, is ``tracker.cli.main``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from tracker.errors import OptionError, TrackerError


class Progress:
    """A progress bar (tqdm, on a terminal only) with the RMS chamfer distance and flags."""

    def __init__(self, label: str, enabled: bool = True):
        self.label = label
        self.enabled = enabled
        self.n = 0
        self._bar = None

    def __call__(self, outcome, total: int) -> None:
        from tracker.util.progress import progress_bar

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


def _run_options(args):
    from tracker.evidence.evidence import EvidenceOptions
    from tracker.fit.solver import SolverOptions
    from tracker.pipeline.options import RunOptions
    from tracker.track.tracker import TrackerOptions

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
        look_ahead={"auto": None, "off": False, "thread": True, "process": None}[args.look_ahead],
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
    from tracker.pipeline.options import RunOptions

    if getattr(args, "body", None) or getattr(args, "no_calibrate", False):
        return "off"
    return "on" if getattr(args, "calibrate", False) else RunOptions().calibrate


def cmd_body(args) -> int:
    from tracker.body.body import Body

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
    from tracker.io.results import FAILURE_FLAGS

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
    from tracker.body.body import Body
    from tracker.pipeline.track_take import track_take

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
    from tracker.pipeline.calibrate_take import calibrate_take
    from tracker.pipeline.track_take import calibration_start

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
    from tracker.io.qcsv import read_q_csv
    from tracker.io.results import read_results
    from tracker.io.trc import read_trc
    from tracker.pipeline.evaluation import evaluate_run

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
    from tracker.io.qcsv import read_q_csv
    from tracker.io.results import read_results
    from tracker.io.trc import read_trc
    from tracker.pipeline.evaluation import evaluate_run
    from tracker.pipeline.track_take import track_take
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
    from tracker.pipeline.batch import batch_report_lines, run_batch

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
