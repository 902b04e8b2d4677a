"""Track a whole take folder into a result folder (what ``tracker track`` runs).

The result folder also keeps ``body.urdf`` (the subject-scaled body the run used) and
``calibration.toml``, so that a result can be viewed, exported or resumed on its own. The
settings are ``tracker.pipeline.options.RunOptions``. This module finds the body and the first
pose (a TRC, a q.csv, or the automatic start), calibrates the subject's shape, writes the
result folder's header files, and hands the opened take to the frame loop
(``tracker.pipeline.frame_loop``).
"""

from __future__ import annotations

import json
import shutil
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from tracker.body.body import Body
from tracker.camera.rig import Rig
from tracker.errors import OptionError, TrackingError
from tracker.ik.start import initial_pose_from_trc
from tracker.io.frames import TakeFrames
from tracker.io.qcsv import read_q_csv
from tracker.io.result_folder import clear_result, hold_result_folder
from tracker.io.results import read_resumable
from tracker.io.take import open_take
from tracker.pipeline.frame_loop import TrackRun, run_frames
from tracker.pipeline.options import RunOptions, options_dict, silhouette_source
from tracker.pipeline.run_record import record_resume
from tracker.track.segmenter_loop import close_segmenter_models, segmenter_models
from tracker.track.tracker import FrameOutcome


def track_take(
    take_dir,
    out_dir,
    *,
    init_trc=None,
    init_q=None,
    body: Body | None = None,
    options: RunOptions | None = None,
    frames: int | None = None,
    resume: bool = False,
    force: bool = False,
    progress: Callable[[FrameOutcome, int], None] | None = None,
    on_resume: Callable[[int, int], None] | None = None,
) -> dict:
    """Track every frame of a take and stream the outputs into ``out_dir``.

    A camera frame that is missing, cannot be decoded or has the wrong size mid-take is a
    missing view for that frame (flag "dropped:<camera>", one warning per camera); the take's
    first frame must be readable in every camera.

    Args:
        take_dir: the take folder (docs/formats.md).
        out_dir: the result folder (created).
        init_trc: TRC whose first frame initialises the pose (IK), and scales the body.
        init_q: q.csv whose first row is the initial configuration (of ``body``).
        body: the body (default: the shipped model; with init_trc and scaling, its scaled copy).
        options: run settings.
        frames: track only the first ``frames`` frames.
        resume: continue an interrupted run in ``out_dir`` from its last complete frame; the
            result is the same, bit for bit, as an unbroken run with the same options. The
            folder is checked first (``tracker.io.result_folder.check_resumable``).
        force: first remove what an earlier run left in ``out_dir``
            (``tracker.io.result_folder.OWNED``: its results, ``tracker eval``'s plot,
            ``tracker export``'s default files); any other file in it stays.
        progress: called after every frame with (outcome, total frames).
        on_resume: called once on a resume, before tracking, with (the first frame it tracks,
            total frames); equal when nothing is left to track.

    The run holds ``out_dir`` (``hold_result_folder``: ``out_dir/.lock``) from before it reads
    or writes anything there until it returns: a second run into the same folder meanwhile
    raises ``TrackingError`` at once.

    Returns:
        the run's summary (also written to summary.json).
    """
    options = options or RunOptions()
    if frames is not None and not (int(frames) == frames and frames >= 1):
        raise OptionError("frames", "an integer >= 1", frames)
    if resume and force:
        raise TrackingError(f"{out_dir}: --resume continues the run there, --force starts it again: give one")
    take_dir, out_dir = Path(take_dir), Path(out_dir)
    opened = open_take(
        take_dir,
        options.image_scale,
        rate=options.rate,
        cameras=options.cameras,
        camera_map=options.camera_map,
    )
    take, rig, work_rig = opened.take, opened.take.rig, opened.rig
    if opened.frames.cameras != rig.names:  # cameras without any frame were left out
        rig = Rig(tuple(rig[name] for name in opened.frames.cameras))
        work_rig = Rig(tuple(work_rig[name] for name in opened.frames.cameras))
    if len(rig) < 2:
        opened.close()
        raise TrackingError(
            f"{take_dir}: tracking needs at least two cameras, the calibration has {len(rig)} ({', '.join(rig.names)})"
        )
    segmenters = start_poses = None
    held = ExitStack()
    try:
        rate = take.frame_rate  # decided (or refused) before any work
        frames_source = opened.frames
        video = (take_dir / "videos").is_dir()
        source = silhouette_source(frames_source, options.silhouettes, video, options.use_masks)
        n_total = take.n_frames if frames is None else min(int(frames), take.n_frames)
        held.enter_context(hold_result_folder(out_dir))  # this run's until it returns
        if force:
            clear_result(out_dir)
        done = read_resumable(out_dir) if resume else None
        if resume and (done is None or len(done[0]) == 0):  # stopped before its first frame: start again
            _say_nothing_to_resume(out_dir, init_trc is None and init_q is None)
            done = None
        if done is not None:
            _check_resume(out_dir, options)
            body = Body.from_urdf(out_dir / "body.urdf")
            if done[1].shape[1] != body.nq:
                raise TrackingError(f"{out_dir}: cannot resume: q.csv has {done[1].shape[1]} values per row, "
                                    f"its body.urdf {body.nq}")  # fmt: skip
            q0 = done[1][0]
            if len(done[0]) < n_total:
                record_resume(out_dir, options, len(done[0]))
            if on_resume is not None:
                on_resume(min(len(done[0]), n_total), n_total)
        else:
            body = body or Body.from_urdf()
            if init_trc is not None:
                body, q0 = initial_pose_from_trc(
                    body, Path(init_trc), scale=options.scale, up=options.init_up
                )
            elif init_q is None:
                segmenters = segmenter_models(options, rig.names)  # the loop goes on with them
                body, q0, start_poses = _auto_start(take_dir, rig, body, options, take.n_frames, segmenters)
            elif init_q is not None:
                _, qs, _ = read_q_csv(init_q)
                if qs.shape[0] == 0 or qs.shape[1] != body.nq:
                    raise TrackingError(f"{init_q}: needs rows of {body.nq} q values, got shape {qs.shape}")
                q0 = qs[0]
            calibration = None
            if options.calibrate in ("on", "auto"):
                from tracker.pipeline.calibrate_take import calibrate_take

                cal = calibrate_take(
                    opened,
                    body,
                    q0,
                    options,
                    source,
                    init_trc=init_trc,
                    segmenters=segmenters,
                    start_poses=start_poses,
                )
                calibration = {**cal.report, "forced": options.calibrate == "on"}
                if options.calibrate == "on" or cal.adopted:
                    body, q0 = cal.result.body, cal.q0
            out_dir.mkdir(parents=True, exist_ok=True)
            if (out_dir / ".resume").is_dir():  # left by an older interrupted resume
                shutil.rmtree(out_dir / ".resume")
            (out_dir / "body.urdf").write_text(body.description.xml)
            # the run uses the body as read back from its own body.urdf, so that a resumed run
            # (which can only read that file) has the very same model
            body = Body.from_urdf(out_dir / "body.urdf")
            rig.save(out_dir / "calibration.toml")
            (out_dir / "run.json").write_text(
                json.dumps(
                    {
                        "options": options_dict(options),
                        "silhouettes": source,
                        "rate": rate.hz,
                        "rate_source": rate.source,
                        **({"calibration": calibration} if calibration else {}),
                    },
                    indent=2,
                )
            )
        # the tracker sees the cameras at the processing resolution; the result keeps the original
        run = TrackRun(
            opened=opened,
            rig=work_rig,
            body=body,
            q0=q0,
            out_dir=out_dir,
            options=options,
            n_total=n_total,
            rate_hz=rate.hz,
            source=source,
            done=done,
            segmenters=segmenters if source == "segmenter" else None,
            progress=progress,
        )
        return run_frames(run)
    finally:
        close_segmenter_models(segmenters)
        opened.close()
        held.close()


def _auto_start(take_dir: Path, rig: Rig, body: Body | None, options: RunOptions, n_frames: int, models=None):
    """Body, first pose and (frames, configurations) of the start frames, from the take's
    first frames' detected keypoints (no TRC); ``models``: the run's segmenters
    (``segmenter_models``), made here when None."""
    from tracker.evidence import segmenter as seg
    from tracker.track.autostart import auto_start

    if not seg.available():
        raise TrackingError(
            "track: no initial pose given (--init TRC or --init-q q.csv), and the automatic start "
            f"needs the person segmenter: {seg.INSTALL_HINT}"
        )
    count = min(int(options.start_frames), n_frames)
    step = max(1, min(5, n_frames // max(count, 1)))  # 5: varied postures, read by decoding
    indices = list(range(0, min(n_frames, step * count), step))[:count]
    near = None if options.subject_near is None else np.array(options.subject_near)
    own = None if models else segmenter_models(options, rig.names)  # made here: closed here
    models = models or own
    from tracker.evidence.segmenter import ModelPool

    try:
        with (
            # the detector: full resolution
            open_take(take_dir, cameras=options.cameras, camera_map=options.camera_map) as full,
            ThreadPoolExecutor(options.workers) as pool,
        ):
            start = auto_start(
                body or Body.from_urdf(),
                rig,
                _read_ahead(full.frames, indices),
                ModelPool(models[0]),
                scale=options.scale,
                near=near,
                landmarks=options.landmarks,
                trackers=models[1],
                pool=pool if options.workers > 1 else None,
            )
    finally:
        close_segmenter_models(own)
    poses = (np.array(start.frames), start.qs) if start.qs is not None and len(start.qs) > 1 else None
    return start.body, start.q, poses


def _read_ahead(frames: TakeFrames, indices: list[int]):
    """(index, images) of ``indices`` in order (``TakeFrames.read``: a bad frame raises), the
    next one decoded meanwhile, each camera in its own thread (a video read in order by one)."""
    readers = {name: ThreadPoolExecutor(1) for name in frames.cameras}

    def submit(i):
        return {name: pool.submit(frames.read_camera, name, i) for name, pool in readers.items()}

    try:
        pending = submit(indices[0]) if indices else None
        for k, i in enumerate(indices):
            images = {name: f.result() for name, f in pending.items()}
            pending = submit(indices[k + 1]) if k + 1 < len(indices) else None
            yield i, images
    finally:
        for pool in readers.values():
            pool.shutdown(wait=True, cancel_futures=True)


def _say_nothing_to_resume(out_dir: Path, auto: bool) -> None:
    """--resume on a folder without a complete frame: the run starts from frame 0, as asked
    without --resume (the automatic start when no first pose is given)."""
    start = ("the automatic start (--init TRC or --init-q q.csv give another first pose)" if auto
             else "the given first pose")  # fmt: skip
    warnings.warn(f"{out_dir}: nothing to resume (no complete frame in q.csv): tracking from frame 0 "
                  f"with {start}", stacklevel=3)  # fmt: skip


def _check_resume(out_dir: Path, options: RunOptions) -> None:
    if not (out_dir / "body.urdf").is_file():
        raise TrackingError(f"{out_dir}: cannot resume, body.urdf is missing from the result folder")
    meta = out_dir / "run.json"
    if meta.is_file():
        record = json.loads(meta.read_text())
        saved = record.get("options", {})
        now = options_dict(options)
        # who builds the evidence changes no result: the workers, and with masks or background
        # subtraction the look-ahead (tracker.evidence.lookahead), in a thread or a process
        same = {"workers", "evidence_process", "init_up"}  # init_up: the start is not redone
        if record.get("silhouettes") not in (None, "segmenter"):
            same.add("look_ahead")
        diff = sorted(k for k in _diff_keys(saved, now) if k not in same)
        if diff:
            warnings.warn(
                f"{out_dir}: resuming with options that differ from the interrupted run's "
                f"({', '.join(diff)}): the result will differ from an unbroken run",
                stacklevel=3,
            )


def _diff_keys(a, b, prefix=""):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in set(a) | set(b):
            yield from _diff_keys(a.get(k), b.get(k), f"{prefix}{k}.")
    elif a != b:
        yield prefix.rstrip(".")


def calibration_start(take_dir, options: RunOptions, *, init_trc=None, init_q=None, urdf=None):
    """(body, q0, silhouette source) of a take as ``track_take`` finds them before it
    calibrates (``tracker calibrate``): IK of the init TRC (scaled unless ``options.scale`` is
    False), the first row of a q.csv, or the automatic start (extra ``video``)."""
    take_dir = Path(take_dir)
    body = Body.from_urdf(urdf)
    with open_take(
        take_dir, options.image_scale, cameras=options.cameras, camera_map=options.camera_map
    ) as opened:
        rig, n = opened.take.rig, opened.take.n_frames
        video = (take_dir / "videos").is_dir()
        source = silhouette_source(opened.frames, options.silhouettes, video, options.use_masks)
    if init_trc is not None:
        body, q0 = initial_pose_from_trc(body, Path(init_trc), scale=options.scale, up=options.init_up)
    elif init_q is not None:
        _, qs, _ = read_q_csv(init_q)
        if qs.shape[0] == 0 or qs.shape[1] != body.nq:
            raise TrackingError(f"{init_q}: needs rows of {body.nq} q values, got shape {qs.shape}")
        q0 = qs[0]
    else:
        body, q0, _ = _auto_start(take_dir, rig, body, options, n)
    return body, q0, source
