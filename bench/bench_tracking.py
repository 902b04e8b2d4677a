"""Benchmark: the tracker on synthetic takes of the shared motion clips.

For every clip: a take is synthesised (6 cameras 640x480, sensor noise), the tracker runs from
the first frame's keypoints (IK with subject scaling) on background-subtracted silhouettes,
with and without the sliding term (and, as ablations, with the paper's chamfer map instead of
the sub-pixel signed one and without the lost-limb search), and a scipy.optimize.least_squares baseline (same robust
residual, finite-difference Jacobian, same bounds) fits a few frames from the same starts as
our solver. An HD row tracks 4 cameras of 1920x1080. Everything is measured in the same run.

The clips are the shared ones (../shared/data/motions: walk run kick punch dance_a) when that
folder is there, else the shipped ones (tracker/data: walk kick), and ``walk_spun``: the walk
turned one turn per second about a horizontal axis (the fast-rotation motion). The scipy comparison runs once
per BLAS thread setting (``--blas-threads``, default 1 and the library's default), both solvers
under the same limit (threadpoolctl, of the dev extra): scipy's ratio moves several-fold with it.

    python bench/bench_tracking.py [--clips walk run ...] [--frames N] [--scipy-frames 3] [--hd-frames 8]

``--stages numba numpy`` prints instead, per clip and contour backend (measured in turn on the
same frames in memory), the median per-frame time of each stage: evidence, contours (every
``extremal_contours`` call of the fit), the rest of the fit (sampling, normal equations, steps)
and the lost-limb search (per call). ``--look-ahead both`` runs each clip, in the same run,
with frame i + 1's evidence built beside frame i's fit (``tracker.evidence.lookahead``, the default
path: ``on``), by the frame loop when its frame asks (``off``: the same results) and, with
``--stages``, with regions around the one-frame prediction alone (``one-frame``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin

from tracker.body import Body
from tracker.contours import extremal_contours
from tracker.evidence.builder import EvidenceBuilder
from tracker.evidence.evidence import EvidenceOptions
from tracker.evidence.lookahead import EvidenceAhead, ahead_evidence_fn
from tracker.fit.solver import FrameSolver, SolverOptions
from tracker.io.qcsv import read_q_csv
from tracker.io.results import read_results
from tracker.io.take import open_take
from tracker.io.trc import read_trc
from tracker.pipeline.evaluation import evaluate_run
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import track_take
from tracker.synth.clip import synthesise_take
from tracker.track.tracker import TrackerOptions

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "motions"
LOCAL = Path(__file__).resolve().parents[1] / "tracker" / "data"
SHARED_CLIPS = ("walk", "run", "kick", "punch", "dance_a")


def default_clips() -> list[str]:
    """The shared clips when ../shared/data/motions has them, else the shipped ones."""
    shared = [c for c in SHARED_CLIPS if (SHARED / f"{c}.trc").is_file()]
    return shared or sorted(p.stem for p in LOCAL.glob("*.trc"))


def thread_limit(threads: str):
    """A context limiting the BLAS/OpenMP threads to ``threads`` ("default": no limit)."""
    from contextlib import nullcontext

    if threads == "default":
        return nullcontext()
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=int(threads))


#: the fast-rotation test motion: a clip spun one turn per second about a horizontal axis
#: (``tracker.synth.spin.spun_trc``), named ``<clip>_spun``
SPUN_SUFFIX = "_spun"


def clip_motion(name: str):
    """What ``synthesise_take`` takes for a clip name: the clip's TRC path, or for
    ``<clip>_spun`` the clip spun one turn per second about the world y axis."""
    if name.endswith(SPUN_SUFFIX):
        from tracker.synth.spin import spun_trc

        return spun_trc(read_trc(clip_path(name[: -len(SPUN_SUFFIX)])), 1.0)
    return clip_path(name)


def clip_path(name: str) -> Path:
    for folder in (SHARED, LOCAL):
        if (folder / f"{name}.trc").is_file():
            return folder / f"{name}.trc"
    raise SystemExit(f"clip {name!r} not found in {SHARED} or {LOCAL}")


def track(
    take: Path,
    out: Path,
    sliding: bool = True,
    subpixel: bool = True,
    limbs: bool = True,
    image_scale=1.0,
    look_ahead: bool | None = None,
) -> dict:
    tracker = TrackerOptions(solver=SolverOptions(sliding=sliding))
    if not limbs:
        tracker = replace(tracker, limbs=None)
    options = RunOptions(
        tracker=tracker,
        evidence=EvidenceOptions(subpixel=subpixel),
        use_masks=False,
        workers=2,
        image_scale=image_scale,
        look_ahead=look_ahead,
    )
    summary = track_take(take, out, init_trc=take / "truth.trc", options=options)
    ev = evaluate_run(read_results(out), read_trc(take / "truth.trc"), read_q_csv(take / "truth_q.csv"))
    lost = int(np.sum(ev.per_frame_mm > 30.0))
    its = [float(r["iterations"]) for r in read_results(out).diagnostics]
    return dict(summary=summary, mpjpe=ev.mpjpe_mm, angle=ev.angle_rms_deg, rms=ev.rms_px, lost=lost,
                it_median=float(np.median(its)), it_mean=float(np.mean(its)), max_frame_mm=float(ev.per_frame_mm.max()))  # fmt: skip


def track_in_memory(
    take: Path, sliding: bool = True, image_scale: float = 1.0, look_ahead: bool | str = True
) -> dict:
    """fps of the tracker on frames already decoded in memory (as from a live camera driver):
    evidence (silhouettes, edges, chamfer maps) + fit, without PNG decoding (nor, at a reduced
    image scale, the resizing, which a camera driver's binning would do); ``look_ahead``: frame
    i + 1's evidence built beside frame i's fit (``tracker.evidence.lookahead``)."""
    from tracker.ik import initial_pose_from_trc
    from tracker.track.tracker import Tracker

    opened = open_take(take, image_scale)
    rig, tf = opened.rig, opened.frames
    frames = [tf.read(i) for i in range(len(tf))]
    builder = EvidenceBuilder.from_take(tf, use_masks=False, workers=2)
    body, q0 = initial_pose_from_trc(Body.from_urdf(), take / "truth.trc")
    tracker = Tracker(body, rig, q0, TrackerOptions(solver=SolverOptions(sliding=sliding)))
    ahead = EvidenceAhead(builder, threaded=look_ahead is True) if look_ahead != "one-frame" else None
    if ahead is not None:
        evidence_fn = ahead_evidence_fn(tracker, ahead, lambda i: (frames[i], None), len(frames))
    else:
        evidence_fn = lambda i, boxes: builder.frame(frames[i], boxes, skip_unboxed=True)  # noqa: E731
    t0 = time.perf_counter()
    outcomes = tracker.run(range(len(frames)), evidence_fn)
    wall = time.perf_counter() - t0
    if ahead is not None:
        ahead.close()
    builder.close()
    tf.close()
    ev_ms = 1e3 * float(np.median([o.evidence_s for o in outcomes]))
    fit_ms = 1e3 * float(np.median([o.fit_s for o in outcomes]))
    return {"fps": len(frames) / wall, "evidence_ms": ev_ms, "fit_ms": fit_ms}


def stages_in_memory(
    take: Path,
    backend: str = "numba",
    image_scale: float | str = 1.0,
    solver: SolverOptions | None = None,
    length: int | None = None,
    on_frame=None,
    look_ahead: bool | str = True,
    evidence: EvidenceOptions | None = None,
) -> dict:
    """Per-frame stage times (ms, medians) of the tracker on frames in memory with one contour
    backend: the fit's ``extremal_contours`` calls and the lost-limb searches are timed by
    wrapping them (the wrappers cost ~1 us a call). ``length``: frames tracked, the take played
    forward and backward as often as needed (default: once through); ``on_frame(i)`` is called
    after each; ``look_ahead``: frame i + 1's evidence built beside frame i's fit
    (``tracker.evidence.lookahead``; "evidence" is then the wait for it plus any rebuild);
    ``evidence``: the evidence settings (default ``EvidenceOptions()``). Also returns the
    MPJPE (mm) of the model's keypoints against the true body's at the true pose, when the
    take is played once through."""
    import tracker.fit.terms
    import tracker.track.tracker
    from tracker.ik import initial_pose_from_trc
    from tracker.track.tracker import Tracker

    clock = {"contours": 0.0, "search": 0.0, "searches": []}
    contours, search = tracker.fit.terms.extremal_contours, tracker.track.tracker.search_limbs

    def timed_contours(*a, **kw):
        t0 = time.perf_counter()
        out = contours(*a, **kw)
        clock["contours"] += time.perf_counter() - t0
        return out

    def timed_search(*a, **kw):
        t0 = time.perf_counter()
        c0 = clock["contours"]
        out = search(*a, **kw)
        dt = time.perf_counter() - t0
        clock["search"] += dt
        clock["contours"] = c0  # the search's own fits count as search
        clock["searches"].append(dt)
        return out

    opened = open_take(take, image_scale)
    rig, tf = opened.rig, opened.frames
    frames = [tf.read(i) for i in range(len(tf))]
    n = len(frames)
    order = [i % (2 * n - 2) for i in range(length or n)] if n > 1 else [0] * (length or 1)
    order = [i if i < n else 2 * n - 2 - i for i in order]  # forward, then backward
    builder = EvidenceBuilder.from_take(tf, evidence, use_masks=False, workers=2)
    body, q0 = initial_pose_from_trc(Body.from_urdf(), take / "truth.trc")
    per_frame, qs = [], []
    ahead = None
    if look_ahead != "one-frame":
        # the process starts before the clock; "serial": the same evidence built when its frame asks
        ahead = EvidenceAhead(builder, process=look_ahead == "process", threaded=look_ahead is True)
    tracker.fit.terms.extremal_contours, tracker.track.tracker.search_limbs = timed_contours, timed_search
    saved = os.environ.get("TRACKER_CONTOURS")
    os.environ["TRACKER_CONTOURS"] = backend  # every contour call of the tracker, not only the fit's
    try:
        trk = Tracker(body, rig, q0, TrackerOptions(solver=solver or SolverOptions()))
        if ahead is not None:
            evidence_fn = ahead_evidence_fn(trk, ahead, lambda k: (frames[order[k]], None), len(order))
        else:
            evidence_fn = lambda k, boxes: builder.frame(frames[order[k]], boxes, skip_unboxed=True)  # noqa: E731
        t0 = time.perf_counter()
        for k in range(len(order)):
            clock["contours"], clock["search"] = 0.0, 0.0
            (o,) = trk.run([k], evidence_fn)
            per_frame.append((o.evidence_s, o.fit_s, clock["contours"], clock["search"]))
            qs.append(o.q)
            if on_frame is not None:
                on_frame(k)
        wall = time.perf_counter() - t0
    finally:
        if saved is None:
            os.environ.pop("TRACKER_CONTOURS")
        else:
            os.environ["TRACKER_CONTOURS"] = saved
        tracker.fit.terms.extremal_contours, tracker.track.tracker.search_limbs = contours, search
        if ahead is not None:
            ahead.close()
        builder.close()
        tf.close()
    ev, fit, con, sea = (1e3 * np.array(v) for v in zip(*per_frame, strict=True))
    mpjpe = float("nan")
    if length is None or length == n:
        truth_body = Body.from_urdf(take / "truth_body.urdf")
        _, qt, _ = read_q_csv(take / "truth_q.csv")
        mpjpe = 1e3 * float(np.mean([np.linalg.norm(body.keypoints(q) - truth_body.keypoints(qt[i]), axis=1).mean()
                                     for i, q in zip(order, qs, strict=True)]))  # fmt: skip
    return {"mpjpe": mpjpe, "fps": len(order) / wall, "evidence_ms": float(np.median(ev)), "fit_ms": float(np.median(fit)),
            "contours_ms": float(np.median(con)), "solve_ms": float(np.median(fit - con - sea)),
            "searches": len(clock["searches"]), "search_ms": 1e3 * float(np.median(clock["searches"] or [np.nan])),
            "q": np.array(qs), "per_frame_ms": 1e3 * np.array(per_frame), "rebuilt": f"{ahead.rebuilt}/{ahead.views}" if ahead is not None else ""}  # fmt: skip


def scipy_baseline(take: Path, frames: list[int]) -> dict:
    """Our solver and scipy's least_squares (2-point FD Jacobian) from identical starts."""
    from scipy.optimize import least_squares

    body = Body.from_urdf(take / "truth_body.urdf")
    opened = open_take(take)
    rig, tf = opened.rig, opened.frames
    _, qt, _ = read_q_csv(take / "truth_q.csv")
    builder = EvidenceBuilder.from_take(tf, use_masks=False)
    options = SolverOptions()
    solver = FrameSolver(body, rig, options)
    out = {"ours_s": [], "scipy_s": [], "ours_mm": [], "scipy_mm": [], "start_mm": [], "nfev": []}
    for f in frames:
        q_pred = pin.integrate(body.model, qt[f - 1], pin.difference(body.model, qt[f - 2], qt[f - 1]))
        ev = builder.take_frame(tf, f)
        evidence = [ev[n] for n in rig.names]
        kt = body.keypoints(qt[f])

        def mm(q, kt=kt):
            return 1e3 * float(np.linalg.norm(body.keypoints(q) - kt, axis=1).mean())

        t0 = time.perf_counter()
        fit = solver.fit(q_pred, evidence)
        out["ours_s"].append(time.perf_counter() - t0)
        out["ours_mm"].append(mm(fit.q))
        out["start_mm"].append(mm(q_pred))
        held = extremal_contours(body, q_pred, rig, samples_per_line=options.samples_per_line)

        def residuals(x, q_pred=q_pred, held=held, evidence=evidence):
            q = pin.integrate(body.model, q_pred, x)
            con = extremal_contours(body, q, rig, samples_per_line=options.samples_per_line, visibility=False)
            r = np.zeros(len(held))
            if len(con) != len(held):
                return r + 50.0  # the pair layout changed: a large, flat residual
            use = held.visible
            for j, e in enumerate(evidence):
                sel = (con.camera == j) & use
                if e is not None and not e.empty and sel.any():
                    s = e.sample(con.points[sel])
                    r[sel] = np.where(s.valid, s.values, 0.0)
            return r

        lo = np.r_[np.full(6, -np.inf), body.lower[7:] - q_pred[7:]]
        hi = np.r_[np.full(6, np.inf), body.upper[7:] - q_pred[7:]]
        x0 = np.clip(np.zeros(body.nv), lo + 1e-12, hi - 1e-12)
        t0 = time.perf_counter()
        sol = least_squares(residuals, x0, jac="2-point", bounds=(lo, hi), loss="huber", f_scale=options.loss_scale,
                            max_nfev=400, x_scale="jac")  # fmt: skip
        out["scipy_s"].append(time.perf_counter() - t0)
        out["scipy_mm"].append(mm(pin.integrate(body.model, q_pred, sol.x)))
        out["nfev"].append(sol.nfev)
    tf.close()
    return {k: float(np.median(v)) for k, v in out.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", nargs="+", default=[*default_clips(), "walk" + SPUN_SUFFIX],
                        help="clip names (default: the shared clips if present, else the shipped ones, and "
                             "walk_spun: the walk turned one turn per second about a horizontal axis)")  # fmt: skip
    parser.add_argument("--frames", type=int, default=None, help="frames per clip (default: all)")
    parser.add_argument("--size", default="640x480")
    parser.add_argument("--cameras", type=int, default=6, help="cameras of the synthetic ring")
    parser.add_argument("--noise", type=float, default=3.0, help="sensor noise sigma, grey levels")
    parser.add_argument("--scipy-frames", type=int, default=3)
    parser.add_argument("--blas-threads", nargs="+", default=["1", "default"],
                        help="BLAS thread limits of the scipy comparison, each run in turn")  # fmt: skip
    parser.add_argument("--hd-frames", type=int, default=8)
    parser.add_argument("--out", default="bench_out/tracking")
    parser.add_argument("--stages", nargs="+", choices=("numba", "numpy"), default=None,
                        help="only the per-stage times with these contour backends (frames in memory)")  # fmt: skip
    parser.add_argument("--distances", nargs="+", choices=("exact", "fast", "opencv"), default=["exact"],
                        help="--stages: the evidence's distance transforms, each in turn: exact Euclidean, "
                             "fast (OpenCV's 5x5 chamfer mask, EvidenceOptions.exact_distances=False), or "
                             "opencv (exact, with OpenCV's calls instead of the compiled kernels: "
                             "EvidenceOptions.compiled_kernels=False, the same evidence)")  # fmt: skip
    parser.add_argument(
        "--repeat", type=int, default=1, help="--stages: interleaved runs per variant (medians)"
    )
    parser.add_argument("--scipy-only", action="store_true",
                        help="only the scipy comparison, on the takes already in --out (made if missing)")  # fmt: skip
    parser.add_argument("--look-ahead", choices=("on", "off", "one-frame", "both", "process", "all"), default="on",
                        help="who builds frame i + 1's evidence (tracker.evidence.lookahead): on (the default path): a "
                             "thread beside frame i's fit; off: the frame loop when the frame asks (the same "
                             "results); one-frame (--stages): regions around the one-frame prediction alone "
                             "(EvidenceBuilder.frame as the loop's callback, the serial path); both: "
                             "each in turn, in the same run")  # fmt: skip
    args = parser.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    root = Path(args.out)
    print("# bench_tracking")
    print(f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cpus, "
          f"python {platform.python_version()}, numpy {np.__version__}")  # fmt: skip
    print(f"settings: {args.cameras} cameras {w}x{h}, noise sigma {args.noise}, background subtraction (no masks), "
          f"init = IK on frame 0 of truth.trc with subject scaling, evidence workers 2")  # fmt: skip
    try:
        import threadpoolctl  # noqa: F401
    except ImportError:
        print("note: threadpoolctl is missing (pip install -e '.[dev]'): the scipy comparison runs "
              "with the default BLAS threads only")  # fmt: skip
        args.blas_threads = ["default"]
    if args.stages:
        stage_table(args, root, (w, h))
        return
    if args.scipy_only:
        scipy_table(args, root, (w, h))
        return
    rows, baseline = [], []
    for clip in args.clips:
        take = root / clip / "take"
        synthesise_take(
            clip_motion(clip),
            take,
            cameras=args.cameras,
            size=(w, h),
            frames=args.frames,
            noise=args.noise,
            seed=1,
        )
        ahead = args.look_ahead == "on"
        on = track(take, root / clip / "sliding", sliding=True, look_ahead=ahead)
        off = track(take, root / clip / "no_sliding", sliding=False, look_ahead=ahead)
        on["memory"] = track_in_memory(take, look_ahead=ahead)
        if args.look_ahead == "both":
            on["ahead"] = track(take, root / clip / "look_ahead", look_ahead=True)
            on["ahead"]["memory"] = track_in_memory(take, look_ahead=True)
        on["paper_map"] = track(take, root / clip / "paper_map", subpixel=False)
        on["no_limbs"] = track(take, root / clip / "no_limb_search", limbs=False)
        on["paper_no_limbs"] = track(
            take, root / clip / "paper_map_no_limb_search", subpixel=False, limbs=False
        )
        rows.append((clip, on, off))
        if args.scipy_frames:
            frames = list(range(2, 2 + args.scipy_frames))
            for threads in args.blas_threads:
                with thread_limit(threads):
                    baseline.append((clip, threads, scipy_baseline(take, frames)))
    print()
    print(f"{'clip':<8} {'frames':>6} {'MPJPE mm':>8} {'max mm':>7} {'angle deg':>9} {'RMS px':>6} {'it med':>6} "
          f"{'it mean':>7} {'lost':>4} {'fps all':>7} {'fps fit':>7} {'ev ms':>6} | {'no-slide MPJPE':>14} "
          f"{'it med':>6} {'it mean':>7}")  # fmt: skip
    for clip, on, off in rows:
        s = on["summary"]
        print(f"{clip:<8} {s['frames']:>6} {on['mpjpe']:8.1f} {on['max_frame_mm']:7.1f} {on['angle']:9.2f} "
              f"{on['rms']:6.2f} {on['it_median']:6.1f} {on['it_mean']:7.2f} {on['lost']:4d} {s['fps']:7.1f} "
              f"{s['fps_fit_only']:7.1f} {s['evidence_ms_per_frame']:6.1f} | {off['mpjpe']:14.1f} "
              f"{off['it_median']:6.1f} {off['it_mean']:7.2f}")  # fmt: skip
    print()
    print("ablations (all else as above): MPJPE mm / lost frames / RMS px / median iterations")
    print(
        f"{'clip':<8} {'full':>22} {'paper chamfer map':>22} {'no limb search':>22} {'paper map, no search':>22}"
    )
    for clip, on, _ in rows:
        cells = [on, on["paper_map"], on["no_limbs"], on["paper_no_limbs"]]
        print(f"{clip:<8} " + " ".join(f"{c['mpjpe']:7.1f} /{c['lost']:3d} /{c['rms']:5.2f} /{c['it_median']:3.0f}" for c in cells))  # fmt: skip
    print()
    print("frames decoded in memory beforehand (evidence + fit, no PNG decoding), median per frame:")
    print(f"{'clip':<8} {'fps':>6} {'evidence ms':>11} {'fit ms':>7}")
    for clip, on, _ in rows:
        m = on["memory"]
        print(f"{clip:<8} {m['fps']:6.1f} {m['evidence_ms']:11.1f} {m['fit_ms']:7.1f}")
    if args.look_ahead == "both":
        print()
        print("look-ahead (frame i + 1's evidence beside frame i's fit) against without, same run:")
        print(f"{'clip':<8} {'MPJPE mm':>8} {'ahead':>6} {'max mm':>7} {'ahead':>6} {'lost':>4} {'ahead':>5} "
              f"{'fps mem':>7} {'ahead':>6}")  # fmt: skip
        for clip, on, _ in rows:
            a = on["ahead"]
            print(f"{clip:<8} {on['mpjpe']:8.2f} {a['mpjpe']:6.2f} {on['max_frame_mm']:7.1f} {a['max_frame_mm']:6.1f} "
                  f"{on['lost']:4d} {a['lost']:5d} {on['memory']['fps']:7.1f} {a['memory']['fps']:6.1f}")  # fmt: skip
    if baseline:
        print()
        print(f"{'clip':<8} {'BLAS thr':>8} {'start mm':>8} {'ours ms':>8} {'ours mm':>8} {'scipy ms':>9} {'scipy mm':>9} "
              f"{'scipy nfev':>10} {'speed-up':>8}   (median over frames; both solvers under the same thread limit)")  # fmt: skip
        for clip, threads, b in baseline:
            print(f"{clip:<8} {threads:>8} {b['start_mm']:8.1f} {1e3 * b['ours_s']:8.1f} {b['ours_mm']:8.1f} "
                  f"{1e3 * b['scipy_s']:9.0f} {b['scipy_mm']:9.1f} {b['nfev']:10.0f} {b['scipy_s'] / b['ours_s']:8.1f}x")  # fmt: skip
    if args.hd_frames:
        take = root / "hd" / "take"
        synthesise_take(clip_path("walk"), take, cameras=4, size=(1920, 1080), frames=args.hd_frames,
                        noise=args.noise, seed=1)  # fmt: skip
        print()
        for label, scale in (("full resolution", 1.0), ("image scale auto (960x540)", "auto")):
            hd = track(take, root / "hd" / str(scale), image_scale=scale)
            mem = track_in_memory(take, image_scale=1.0 if scale == 1.0 else 0.5)
            s = hd["summary"]
            print(f"HD: 4 cameras 1920x1080, walk, {s['frames']} frames, {label}: MPJPE {hd['mpjpe']:.1f} mm, "
                  f"RMS {hd['rms']:.2f} px, fps end to end {s['fps']:.1f} (PNG decoding included); from memory "
                  f"{mem['fps']:.1f} fps, evidence {mem['evidence_ms']:.1f} ms, fit {mem['fit_ms']:.1f} ms per frame")  # fmt: skip
    all_on = [r[1] for r in rows]
    print()
    print(
        "targets: MPJPE <= 20 mm, RMS <= 1 px, median iterations <= 5, no lost frame (> 30 mm), "
        ">= 30 fps with evidence, >= 20x faster than scipy"
    )
    print(f"measured: MPJPE {max(r['mpjpe'] for r in all_on):.1f} mm (worst clip), RMS {max(r['rms'] for r in all_on):.2f} px, "
          f"median it {max(r['it_median'] for r in all_on):.1f}, lost {sum(r['lost'] for r in all_on)}, "
          f"fps {min(r['summary']['fps'] for r in all_on):.1f} with PNG decoding, "
          f"{min(r['memory']['fps'] for r in all_on):.1f} from memory (slowest clip)")  # fmt: skip
    (root / "summary.json").write_text(json.dumps({c: {"on": {k: (v if k not in ("paper_map", "no_limbs", "paper_no_limbs") else {kk: vv for kk, vv in v.items() if kk != "summary"}) for k, v in on.items() if k != "summary"},
                                                       "off": {k: v for k, v in off.items() if k != "summary"}}
                                                   for c, on, off in rows}, indent=2))  # fmt: skip


def scipy_table(args, root: Path, size: tuple[int, int]) -> None:
    """``--scipy-only``: our solver against scipy's from the same starts, per clip and BLAS
    thread limit (both solvers under it), on the takes of ``root`` (synthesised if missing)."""
    print(
        f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}; frames 2-{1 + args.scipy_frames} of each clip"
    )
    print(f"{'clip':<8} {'BLAS thr':>8} {'start mm':>8} {'ours ms':>8} {'ours mm':>8} {'scipy ms':>9} {'scipy mm':>9} "
          f"{'scipy nfev':>10} {'speed-up':>8}   (median over frames; both solvers under the same thread limit)")  # fmt: skip
    for clip in args.clips:
        take = root / clip / "take"
        if not (take / "take.json").is_file():
            synthesise_take(clip_motion(clip), take, cameras=args.cameras, size=size, frames=args.frames,
                            noise=args.noise, seed=1)  # fmt: skip
        for threads in args.blas_threads:
            with thread_limit(threads):
                b = scipy_baseline(take, list(range(2, 2 + args.scipy_frames)))
            print(f"{clip:<8} {threads:>8} {b['start_mm']:8.1f} {1e3 * b['ours_s']:8.1f} {b['ours_mm']:8.1f} "
                  f"{1e3 * b['scipy_s']:9.0f} {b['scipy_mm']:9.1f} {b['nfev']:10.0f} {b['scipy_s'] / b['ours_s']:8.1f}x", flush=True)  # fmt: skip
    print(f"load average after {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


def stage_table(args, root: Path, size: tuple[int, int]) -> None:
    """The ``--stages`` table: per clip, each variant (contour backend x look-ahead x distance
    transform) in turn on the same take, ``--repeat`` times interleaved; medians of the runs."""
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}; per frame medians, ms; "
          f"search: per call; variants in turn on the same frames in memory, median of {args.repeat} "
          "interleaved runs (fps range in brackets); MPJPE: keypoints vs the true body's")  # fmt: skip
    print(f"{'clip':<8} {'variant':<19} {'fps':>6} {'(range)':>13} {'evidence':>8} {'fit':>6} {'contours':>8} "
          f"{'solve':>6} {'searches':>8} {'search':>7} {'MPJPE':>6} {'rebuilt':>9}")  # fmt: skip
    modes = {"off": ("serial",), "on": (True,), "one-frame": ("one-frame",), "both": ("one-frame", "serial", True),
             "process": ("process",), "all": ("one-frame", "serial", True, "process")}[args.look_ahead]  # fmt: skip
    for clip in args.clips:
        take = root / clip / "take"
        synthesise_take(clip_motion(clip), take, cameras=args.cameras, size=size, frames=args.frames,
                        noise=args.noise, seed=1)  # fmt: skip
        variants = [(b, a, d) for b in args.stages for a in modes for d in args.distances]
        for backend in args.stages:
            stages_in_memory(take, backend, length=2)  # warm-up: compiled kernels loaded from the cache
        runs: dict = {v: [] for v in variants}
        for _ in range(args.repeat):
            for v in variants:
                backend, ahead, dist = v
                evidence = EvidenceOptions(exact_distances=dist != "fast", compiled_kernels=dist != "opencv")
                runs[v].append(stages_in_memory(take, backend, look_ahead=ahead, evidence=evidence))
        for v in variants:
            backend, ahead, dist = v
            rs = runs[v]
            med = {k: float(np.median([r[k] for r in rs])) for k in ("fps", "evidence_ms", "fit_ms", "contours_ms",
                                                                     "solve_ms", "search_ms", "mpjpe")}  # fmt: skip
            fps = [r["fps"] for r in rs]
            label = (
                backend
                + {True: "", "process": "+process", "serial": "+serial", "one-frame": "+1frame"}[ahead]
                + {"exact": "", "fast": "+5x5", "opencv": "+opencv"}[dist]
            )
            print(f"{clip:<8} {label:<19} {med['fps']:6.1f} {f'({min(fps):.1f}-{max(fps):.1f})':>13} "
                  f"{med['evidence_ms']:8.1f} {med['fit_ms']:6.1f} {med['contours_ms']:8.1f} {med['solve_ms']:6.1f} "
                  f"{rs[0]['searches']:8d} {med['search_ms']:7.0f} {med['mpjpe']:6.2f} {rs[0]['rebuilt']:>9}")  # fmt: skip
        if len(variants) > 1:
            qs = [runs[v][0]["q"] for v in variants]
            print(f"{clip:<8} q of every frame, max abs difference from the first variant: "
                  + ", ".join(f"{np.abs(q - qs[0]).max():.1e}" for q in qs[1:]))  # fmt: skip
    print(f"load average after {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
