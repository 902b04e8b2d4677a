"""What the ``tracker`` commands do: one ``cmd_<name>(args) -> exit status`` per sub-command.

``args`` is the ``argparse.Namespace`` that ``tracker.cli.parser.build_parser`` parses; the
tracking flags become a ``RunOptions`` in ``_run_options``. ``Progress`` (the progress bar of the
tracking commands) and the lines printed beside the reports are in ``tracker.cli.messages``. The entry point, with the error reporting, is ``tracker.cli.main``.
"""

from __future__ import annotations

import json
import shlex
import sys
import time
from dataclasses import replace
from pathlib import Path

from tracker.cli.messages import (
    Progress,
    calibration_line,
    next_line,
    prepare_demo_out,
    result_next_lines,
    resuming_line,
    shape_line,
    track_report,
)
from tracker.errors import OptionError, TrackerError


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
        silhouette_weight=args.silhouette_weight,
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
        camera_map=getattr(args, "camera_map", None),
        subject_near=getattr(args, "subject_near", None),
        init_up=getattr(args, "init_up", "auto"),
        keypoints_every=getattr(args, "keypoints_every", 1),
    )


def _calibrate_setting(args) -> str:
    """RunOptions.calibrate from --body / --calibrate / --no-calibrate (a given body is used as is)."""
    from tracker.pipeline.options import RunOptions

    if getattr(args, "body", None) or getattr(args, "no_calibrate", False):
        return "off"
    return "on" if getattr(args, "calibrate", False) else RunOptions().calibrate


def _trc_up(command: str, path, setting: str, flag: str, say: bool = True) -> str:
    """How a TRC given on the command line is read ("z" or "y", ``tracker.io.trc.trc_vertical``),
    with one line saying which vertical axis was taken (``say``; a warning instead when its
    markers cannot tell or disagree with ``flag``)."""
    from tracker.io.trc import trc_vertical

    try:
        vertical = trc_vertical(path, setting, flag)
    except TrackerError:  # a bad file is reported where the command reads it, in its order
        return setting
    if say and vertical.message:
        print(f"{command}: {vertical.message}")
    return vertical.up


#: The line ``tracker track`` and ``tracker calibrate`` print when no start pose is given.
AUTO_START_LINE = ("start pose: the automatic start (no --init or --init-q: 2-D keypoints of the "
                   "first frames triangulated, then IK)")  # fmt: skip


def cmd_body(args) -> int:
    from tracker.body.body import Body

    print(Body.from_urdf(args.urdf).summary())
    return 0


def cmd_synth(args) -> int:
    from tracker.synth.clip import shipped_clip, synthesise_take

    if args.mesh is not None:
        return _synth_mesh(args)
    motion = shipped_clip(args.motion)
    info = synthesise_take(
        motion,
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
        motion_up=_trc_up("synth", motion, args.motion_up, "--motion-up", not args.json),
        carry_root=args.carry_root,
    )
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    if info["frames_note"]:
        print(f"synth: {info['frames_note']}")
    ik = info["ik_mean_residual_mm"]
    print(f"synth: wrote {info['frames']} frames at {info['rate']:g} Hz from {len(info['cameras'])} cameras "
          f"({', '.join(info['cameras'])}) into {info['take']}; the motion was fitted to the body "
          f"within {ik['mean']:.1f} mm on average (max {ik['max']:.1f} mm)")  # fmt: skip
    take = Path(info["take"])
    print(next_line("tracker", "track", take, "--init", take / "truth.trc", "--out", "result/"))
    return 0


def _synth_mesh(args) -> int:
    """``tracker synth --mesh``: a realistic body's take (``tracker.synth.mesh_take``)."""
    from tracker.synth.mesh_take import synthesise_mesh_take

    if args.loop != 1:
        raise OptionError("--loop", "1 with --mesh (a mesh motion is rendered as it is)", args.loop)
    info = synthesise_mesh_take(args.mesh, args.out, cameras=args.cameras, size=args.size, rig_path=args.rig,
                                frames=args.frames, seed=args.seed, noise=args.noise, clutter=args.clutter,
                                progress=not args.quiet)  # fmt: skip
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"synth: wrote {info['frames']} frames at {info['rate']:g} Hz of the mesh {info['mesh']} from "
          f"{len(info['cameras'])} cameras ({', '.join(info['cameras'])}) into {info['take']}; truth.trc holds "
          "the mesh skeleton's joints (not our body's: tracker eval reports the offset-free error and the IK floor)")  # fmt: skip
    take = Path(info["take"])
    print(next_line("tracker", "track", take, "--init", take / "truth.trc", "--out", "result/",
                    why="from the true joints' first frame; then tracker eval with --truth"))  # fmt: skip
    return 0


def _say_if(say, line: str | None) -> None:
    if line:
        say(line)


def cmd_track(args) -> int:
    from tracker.body.body import Body
    from tracker.pipeline.track_take import track_take

    inits = args.init or []
    if args.max_people != 1:
        from tracker.cli.people import track_people_command

        options = replace(_run_options(args), calibrate="off")  # no shape calibration with several people
        if inits:
            options = replace(
                options, init_up=_trc_up("track", inits[0], args.init_up, "--init-up", not args.json)
            )
        return track_people_command(args, inits, options)
    if len(inits) > 1:
        raise TrackerError(f"track: {len(inits)} --init files for one person: several people need "
                           f"--max-people {len(inits)} or more")  # fmt: skip
    args.init = inits[0] if inits else None
    out = Path(args.out)
    if not args.resume and not args.force and (out / "q.csv").is_file():
        raise TrackerError(
            f"{out} already holds a result (q.csv): --resume continues it, --force overwrites it, "
            "or give another --out"
        )
    options = _run_options(args)
    if args.init is not None:  # the axis told once, here, with the line saying it
        options = replace(
            options, init_up=_trc_up("track", args.init, args.init_up, "--init-up", not args.json)
        )
    say = (lambda line: None) if args.json else print
    if not args.resume and (line := calibration_line("track", Path(args.take))):
        say(line)
    summary = track_take(
        args.take,
        args.out,
        init_trc=args.init,
        init_q=args.init_q,
        body=Body.from_urdf(args.body or args.urdf) if (args.body or args.urdf) else None,
        options=options,
        frames=args.frames,
        resume=args.resume,
        force=args.force,
        progress=Progress("track", not args.quiet),
        on_resume=lambda start, total: _say_if(say, resuming_line("track", out, start, total)),
    )
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        lines = track_report(summary, out, Path(args.take))
        if args.init is None and args.init_q is None and not args.resume:
            lines.insert(-1, f"track: {AUTO_START_LINE}")
        if not args.resume and (line := shape_line("track", out)):
            lines.insert(-1, line)
        print("\n".join(lines))
    return 0


def cmd_calibrate(args) -> int:
    from tracker.pipeline.calibrate_take import calibrate_take
    from tracker.pipeline.track_take import calibration_start

    options = _run_options(args)
    if args.init is not None:
        options = replace(
            options, init_up=_trc_up("calibrate", args.init, args.init_up, "--init-up", not args.json)
        )
    frames = [int(f) for f in args.frames.split(",")] if args.frames else None
    if not args.json:
        _say_if(print, calibration_line("calibrate", Path(args.take)))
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
        if args.init is None and args.init_q is None:
            print(f"calibrate: {AUTO_START_LINE}")
        print(f"calibrate: wrote {out}; next: {_calibrated_track(args, out)}")
    return 0


def _calibrated_track(args, urdf: Path) -> str:
    """The ``tracker track`` command on the calibrated body, with the start pose and the cameras
    the calibration used (its poses are the start's: another start gives another track)."""
    words = ["tracker", "track", str(args.take), "--body", str(urdf)]
    for flag, value in (("--init", args.init), ("--init-q", args.init_q)):
        if value is not None:
            words += [flag, str(value)]
    if args.init is not None and args.init_up != "auto":
        words += ["--init-up", args.init_up]
    if getattr(args, "camera_subset", None):
        words += ["--cameras", ",".join(args.camera_subset)]
    if getattr(args, "camera_map", None):
        words += ["--camera-map", ",".join(f"{c}={f}" for c, f in args.camera_map)]
    if getattr(args, "subject_near", None) is not None and args.init is None and args.init_q is None:
        words += ["--subject-near", ",".join(f"{v:g}" for v in args.subject_near)]
    return " ".join(shlex.quote(w) for w in [*words, "--out", "result/"])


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
    return result_next_lines(result, view=True)


def cmd_eval(args) -> int:
    from tracker.body.body import Body
    from tracker.io.qcsv import read_q_csv
    from tracker.io.results import read_results
    from tracker.io.trc import read_trc
    from tracker.pipeline.evaluation import evaluate_run

    results = read_results(args.result)
    truth_q = read_q_csv(args.truth_q) if args.truth_q else None
    if truth_q is None:
        guess = Path(args.truth).with_name("truth_q.csv")
        truth_q = read_q_csv(guess) if guess.is_file() else None
    truth = read_trc(args.truth, up=_trc_up("eval", args.truth, args.truth_up, "--truth-up"))
    body_urdf = Path(args.result) / "body.urdf"
    run_body = Body.from_urdf(body_urdf) if body_urdf.is_file() else None
    # a truth that is not our body's (no truth_q.csv: a mesh's skeleton, mocap): the IK floor too
    floor = args.floor if args.floor is not None else truth_q is None
    ev = evaluate_run(results, truth, truth_q, body=run_body, floor=floor)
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
    if replacing := prepare_demo_out(out, args.force):
        say(replacing)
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
    from tracker.cli.kernels import batch_compile_line
    from tracker.pipeline.batch import batch_report_lines, run_batch
    from tracker.pipeline.chunks import OVERLAP, plan_chunks

    if args.frames is not None and args.frames < 1:  # refused once here, not in every take's row
        raise OptionError("frames", "an integer >= 1", args.frames)
    if args.chunk is not None:
        plan_chunks(0, args.chunk, OVERLAP if args.overlap is None else args.overlap)
    _say_if(print, batch_compile_line(args.scheduler))
    report = run_batch(args.root, args.out, options=_run_options(args), frames=args.frames,
                       scheduler=args.scheduler, n_workers=args.n_workers, chunk=args.chunk,
                       overlap=args.overlap, progress=not args.quiet, init=args.init)  # fmt: skip
    print("\n".join(batch_report_lines(report, Path(args.out))))
    return 1 if report.count("failed") else 0


def cmd_export(args) -> int:
    from tracker.io.export import export_result

    out = export_result(
        args.result, args.format, args.out, units=args.units, up=args.up, rest=args.rest, pad=args.pad
    )
    print(f"wrote {out}")
    return 0
