"""Track a whole take folder into a result folder (what ``tracker track`` runs).

The result folder also keeps ``body.urdf`` (the subject-scaled body the run used) and
``calibration.toml``, so that a result can be viewed, exported or resumed on its own.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import time
import warnings
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from tracker.body import Body
from tracker.camera import Rig
from tracker.errors import FormatError, OptionError, TrackingError
from tracker.evidence.builder import Evidence, EvidenceBuilder, EvidenceOptions
from tracker.evidence.frames import TakeFrames
from tracker.evidence.roi import Roi
from tracker.io.results import ResultWriter, read_q_csv
from tracker.io.trc import read_trc
from tracker.tracking import FrameOutcome, Tracker, TrackerOptions, summarise


@dataclass(frozen=True)
class RunOptions:
    """Settings of a tracking run.

    Attributes:
        tracker: frame loop and solver settings.
        evidence: image evidence settings.
        scale: scale the body's segments to the subject from the init TRC (IK) first.
        workers: threads building the cameras' evidence in parallel (the result does not depend
            on it).
        use_masks: use the take's masks/ when present; False: background subtraction always.
        image_scale: process the images at this fraction of their resolution (the cameras are
            scaled to match, ``Rig.scaled``); "auto": the largest of 1, 1/2, 1/3, ... that
            brings every image to at most ``AUTO_MAX_HEIGHT`` rows, which keeps HD takes
            near the cost of VGA ones.
    """

    tracker: TrackerOptions = field(default_factory=TrackerOptions)
    evidence: EvidenceOptions = field(default_factory=EvidenceOptions)
    scale: bool = True
    workers: int = 2
    use_masks: bool = True
    image_scale: float | str = "auto"
    silhouettes: str = "auto"
    start_frames: int = 5

    def __post_init__(self):
        if self.silhouettes not in SILHOUETTE_SOURCES:
            raise TrackingError(
                f"silhouettes must be one of {', '.join(SILHOUETTE_SOURCES)}, got {self.silhouettes!r}"
            )
        if int(self.start_frames) < 1:
            raise TrackingError(f"start_frames must be >= 1, got {self.start_frames}")
        if not (isinstance(self.workers, int) and self.workers >= 1):
            raise OptionError("RunOptions.workers", "an integer >= 1 (threads)", self.workers)
        # image_scale is checked by image_scale_for, against the rig


#: Silhouette sources, "auto" first; the others in the order "auto" tries them.
SILHOUETTE_SOURCES = ("auto", "masks", "background", "segmenter", "temporal")


def silhouette_source(take: TakeFrames, setting: str, video: bool, use_masks: bool = True) -> str:
    """The silhouette source a run uses (``RunOptions.silhouettes``).

    Raises:
        TrackingError: a forced source the take or the installation lacks (with what to do).
        SegmenterUnavailable: "segmenter" asked without the ``video`` extra (install command).
    """
    from tracker import segmenter

    names = list(take.cameras)
    has_masks = use_masks and all(take.has_masks(n) for n in names)
    has_background = all(take.background_frames(n) for n in names)
    if setting == "masks" and not all(take.has_masks(n) for n in names):
        lacking = [n for n in names if not take.has_masks(n)]
        raise TrackingError(f"--silhouettes masks: no masks/ for camera(s) {', '.join(lacking)}")
    if setting == "background" and not has_background:
        lacking = [n for n in names if not take.background_frames(n)]
        raise TrackingError(
            f"--silhouettes background: no background/ frames for camera(s) {', '.join(lacking)}"
        )
    if setting == "segmenter" and not segmenter.available():
        raise segmenter.SegmenterUnavailable()
    if setting != "auto":
        return setting
    if has_masks:
        return "masks"
    if has_background:
        return "background"
    if segmenter.available():
        return "segmenter"
    if video:
        warnings.warn(
            "no masks, no empty-scene frames and no segmenter: silhouettes from a background "
            "estimated over the take itself, which fails when the scene has no empty frame or "
            f"other people move; for real video install the segmenter: {segmenter.INSTALL_HINT}",
            stacklevel=3,
        )
    return "temporal"


#: Image height (rows) that image_scale="auto" brings every camera down to.
AUTO_MAX_HEIGHT = 600


def image_scale_for(rig: Rig, setting: float | str) -> float:
    """The processing scale of a rig for a RunOptions.image_scale setting."""
    if setting == "auto":
        tallest = max(cam.height for cam in rig.cameras)
        return 1.0 / max(1, int(np.ceil(tallest / AUTO_MAX_HEIGHT)))
    try:
        value = float(setting)
    except (TypeError, ValueError):
        raise TrackingError(f"image_scale must be a number in (0, 1] or 'auto', got {setting!r}") from None
    if not 0 < value <= 1:
        raise TrackingError(f"image_scale must be in (0, 1], got {value}")
    return value


def calibration_path(take_dir: Path) -> Path:
    """The take's calibration file: ``calibration.toml``, else the one calibration file (TOML
    or Qualisys ``.qca.txt``) in the take folder or its ``calibration/`` folder (Pose2Sim's
    layout).

    Raises:
        FormatError: no take folder, no calibration, or several candidates.
    """
    take_dir = Path(take_dir)
    if not take_dir.is_dir():
        raise FormatError(f"{take_dir}: no such take folder")
    if (take_dir / "calibration.toml").is_file():
        return take_dir / "calibration.toml"
    found = []
    for folder in (take_dir, take_dir / "calibration"):
        if folder.is_dir():
            found += sorted(p for p in folder.glob("*.qca.txt") if p.is_file())
            if folder != take_dir:
                found += sorted(p for p in folder.glob("*.toml") if p.is_file())
    if not found:
        raise FormatError(
            f"{take_dir}: no calibration.toml in the take folder (nor a .toml or Qualisys .qca.txt "
            "in calibration/)"
        )
    if len(found) > 1:
        raise FormatError(f"{take_dir}: several calibration files ({', '.join(map(str, found))}); keep one")
    return found[0]


def load_rig(take_dir: Path) -> Rig:
    """The take's calibration (``calibration_path``)."""
    return Rig.load(calibration_path(take_dir))


def initial_pose_from_trc(
    body: Body, trc_path: Path, scale: bool = True, frame: int = 0
) -> tuple[Body, np.ndarray]:
    """Body (scaled to the subject when ``scale``) and its q fitted to one TRC frame.

    Every body keypoint must be a marker of the file (a missing column is a wrong marker set:
    the error names the missing ones); markers that are not body keypoints are ignored. A
    keypoint without a position (NaN, a blank cell) at ``frame`` is an occlusion: a warning
    names it and the frame, and the pose is fitted without it, as long as the pelvis (RHip,
    LHip) and at least 3 keypoints remain. Scaling uses every frame, each without its NaNs.

    Raises:
        TrackingError: missing markers, a frame out of range, too few keypoints at ``frame``.
        FormatError: an infinite coordinate (names marker and frame), or a malformed file.
    """
    from tracker.ik import fit_keypoints, fit_subject

    trc = read_trc(trc_path)
    if not 0 <= frame < trc.points.shape[0]:
        raise TrackingError(f"{trc_path}: has {trc.points.shape[0]} frames, frame {frame} asked")
    missing = [n for n in body.keypoint_names if n not in trc.names]
    if missing:
        raise TrackingError(
            f"{trc_path}: lacks required marker(s) {', '.join(missing)} "
            f"(the body's keypoints are {', '.join(body.keypoint_names)})"
        )
    infinite = np.argwhere(np.isinf(trc.points))
    if len(infinite):
        f, k, _ = infinite[0]
        raise FormatError(
            f"{trc_path}: frame {f} (Frame# {trc.frame_numbers[f]}): marker {trc.names[k]!r} has an "
            "infinite coordinate (leave the cells blank for a missing marker)"
        )
    points = trc.frame(frame)
    targets = {n: points[n] for n in body.keypoint_names}
    absent = [n for n, p in targets.items() if not np.all(np.isfinite(p))]
    if absent:
        warnings.warn(
            f"{trc_path}: frame {frame} (Frame# {trc.frame_numbers[frame]}): no position for "
            f"{', '.join(absent)}; the initial pose is fitted without them",
            stacklevel=2,
        )
    try:
        if scale:
            body = fit_subject(body, trc)
        result = fit_keypoints(body, targets, warn=False)
    except TrackingError as exc:
        raise TrackingError(f"{trc_path}: frame {frame}: {exc}") from None
    return body, result.q


def _options_dict(options: RunOptions) -> dict:
    return json.loads(json.dumps(asdict(options), default=str))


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
    progress: Callable[[FrameOutcome, int], None] | None = None,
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
            result is the same, bit for bit, as an unbroken run with the same options.
        progress: called after every frame with (outcome, total frames).

    Returns:
        the run's summary (also written to summary.json).
    """
    options = options or RunOptions()
    if frames is not None and not (int(frames) == frames and frames >= 1):
        raise OptionError("frames", "an integer >= 1", frames)
    take_dir, out_dir = Path(take_dir), Path(out_dir)
    rig = load_rig(take_dir)
    image_scale = image_scale_for(rig, options.image_scale)
    take = TakeFrames(take_dir, {cam.name: cam.size for cam in rig.cameras}, scale=image_scale)
    if take.cameras != rig.names:  # cameras without any frame were left out
        rig = Rig(tuple(rig[name] for name in take.cameras))
    if len(rig) < 2:
        take.close()
        raise TrackingError(
            f"{take_dir}: tracking needs at least two cameras, the calibration has {len(rig)} ({', '.join(rig.names)})"
        )
    try:
        video = (take_dir / "videos").is_dir()
        source = silhouette_source(take, options.silhouettes, video, options.use_masks)
        n_total = len(take) if frames is None else min(int(frames), len(take))
        done = _read_done(out_dir) if resume else None
        if done is not None and len(done[0]) == 0 and (init_trc is not None or init_q is not None):
            done = None  # stopped before its first frame was written: start again
        if done is not None:
            _check_resume(out_dir, options)
            body = Body.from_urdf(out_dir / "body.urdf")
            if len(done[0]) == 0 or done[1].shape[1] != body.nq:
                raise TrackingError(f"{out_dir}: nothing to resume (q.csv has no complete row for this body)")
            q0 = done[1][0]
        else:
            if resume and init_trc is None and init_q is None and not (out_dir / "body.urdf").is_file():
                raise TrackingError(f"{out_dir}: nothing to resume (no q.csv) and no initial pose given")
            body = body or Body.from_urdf()
            if init_trc is not None:
                body, q0 = initial_pose_from_trc(body, Path(init_trc), scale=options.scale)
            elif init_q is None:
                body, q0 = _auto_start(take_dir, rig, body, options, len(take))
            elif init_q is not None:
                _, qs, _ = read_q_csv(init_q)
                if qs.shape[0] == 0 or qs.shape[1] != body.nq:
                    raise TrackingError(f"{init_q}: needs rows of {body.nq} q values, got shape {qs.shape}")
                q0 = qs[0]
            out_dir.mkdir(parents=True, exist_ok=True)
            if (out_dir / ".resume").is_dir():  # left by an older interrupted resume
                shutil.rmtree(out_dir / ".resume")
            (out_dir / "body.urdf").write_text(body.description.xml)
            # the run uses the body as read back from its own body.urdf, so that a resumed run
            # (which can only read that file) has the very same model
            body = Body.from_urdf(out_dir / "body.urdf")
            rig.save(out_dir / "calibration.toml")
            (out_dir / "run.json").write_text(
                json.dumps({"options": _options_dict(options), "silhouettes": source}, indent=2)
            )
        # the tracker sees the cameras at the processing resolution; the result keeps the original
        work_rig = rig if image_scale == 1.0 else rig.scaled(image_scale)
        return _track(take, work_rig, body, q0, out_dir, options, n_total, done, progress, take_dir, source)
    finally:
        take.close()


def _auto_start(take_dir: Path, rig: Rig, body: Body | None, options: RunOptions, n_frames: int):
    """Body and first pose from the take's first frames' detected keypoints (no TRC)."""
    from tracker import segmenter as seg
    from tracker.autostart import auto_start

    if not seg.available():
        raise TrackingError(
            "track: no initial pose given (--init TRC or --init-q q.csv), and the automatic start "
            f"needs the person segmenter: {seg.INSTALL_HINT}"
        )
    count = min(int(options.start_frames), n_frames)
    step = max(1, min(10, n_frames // max(count, 1)))
    indices = list(range(0, min(n_frames, step * count), step))[:count]
    full = TakeFrames(take_dir, {cam.name: cam.size for cam in rig.cameras}, scale=1.0)
    try:
        frames = [(i, full.read(i)) for i in indices]
    finally:
        full.close()
    start = auto_start(body or Body.from_urdf(), rig, frames, seg.MediaPipeSegmenter(), scale=options.scale)
    return start.body, start.q


def _track(
    take, rig, body, q0, out_dir, options, n_total, done, progress, take_dir, source="temporal"
) -> dict:
    tracker = Tracker(body, rig, q0, options.tracker)
    if source == "segmenter":
        from tracker.evidence.segmented import SegmenterEvidence
        from tracker.segmenter import MediaPipeSegmenter

        builder = SegmenterEvidence(MediaPipeSegmenter(), options.evidence, workers=options.workers)
    else:
        builder = EvidenceBuilder.from_take(
            take, options.evidence, workers=options.workers, use_masks=source == "masks"
        )
    use_masks = source == "masks"
    reader = FramePrefetcher(take, use_masks=use_masks)
    backup = out_dir / ".resume"
    writer = ResultWriter(out_dir, body.joint_names, body.keypoint_names, _rate(take_dir))
    start = 0
    wall0 = time.perf_counter()
    warned: set[str] = set()
    try:
        if done is not None:
            frames_done, qs, rows = done
            start = min(len(frames_done), n_total)
            for i in range(start):
                writer.write(int(frames_done[i]), qs[i], body.keypoints(qs[i]), _row_values(rows[i]))
            tracker.restore(qs[:start], rows[:start])
            if backup.is_dir():
                shutil.rmtree(backup)
        problems: dict[str, str] = {}
        empty: list[str] = []

        def evidence_fn(i, boxes):
            images, masks, bad = reader.get(i, next_index=i + 1 if i + 1 < n_total else None)
            problems.clear()
            problems.update(bad)
            good = {n: im for n, im in images.items() if n not in bad}
            # no boxes: the tracker has no prediction to trust (coasting), use the whole images
            kept_masks = masks and {n: m for n, m in masks.items() if n not in bad}
            if source == "segmenter":
                evidence = builder.frame(good, boxes)
            else:
                evidence = builder.frame(good, boxes, kept_masks, skip_unboxed=bool(boxes))
            for name in bad:
                if name not in warned:
                    warned.add(name)
                    warnings.warn(
                        f"camera {name!r}: frame {i} unreadable, tracked without that view ({bad[name]}); "
                        "later drops of this camera are flagged in frames.csv only",
                        stacklevel=2,
                    )
                evidence[name] = Evidence.none(
                    name, rig[name].size, Roi(0, 0, 0, 0), f"unreadable: {bad[name]}"
                )
            # views where the person was predicted but no silhouette was found (gone black,
            # noise, the person left that view): a note per camera
            empty.clear()
            empty.extend(
                n for n, e in evidence.items() if n not in bad and e.empty and _silhouette_fault(e.reason)
            )
            return evidence

        for i in range(start, n_total):
            outcome = tracker.step(i, evidence_fn)
            notes = tuple(f"dropped:{name}" for name in rig.names if name in problems)
            notes += tuple(f"empty:{name}" for name in rig.names if name in empty)
            if notes:
                outcome = replace(outcome, flags=outcome.flags + notes)
            writer.write(outcome.frame, outcome.q, outcome.keypoints, outcome.diagnostics())
            if progress is not None:
                progress(outcome, n_total)
            if (i + 1) % SUMMARY_EVERY == 0:
                writer.write_summary(_summary(writer, time.perf_counter() - wall0, take_dir, rig, start))
        summary = _summary(writer, time.perf_counter() - wall0, take_dir, rig, start)
        writer.write_summary(summary)
    finally:
        reader.close()
        writer.close()
        builder.close()
    return summary


def _silhouette_fault(reason: str) -> bool:
    """True for a view without evidence because of its image (not its predicted box)."""
    return reason.startswith(("silhouette", "blank"))


#: summary.json is rewritten every this many frames (and at the end).
SUMMARY_EVERY = 50


def _summary(writer: ResultWriter, wall_s: float, take_dir, rig: Rig, start: int) -> dict:
    rows = writer.records
    summary = summarise(rows[start:], wall_s)  # timings and fps: this session's frames
    totals = summarise(rows)
    for key in ("frames", "flagged_frames", "flags", "flag_counts", "median_iterations",
                "mean_iterations", "rms_px_mean", "rms_px_median"):  # fmt: skip
        summary[key] = totals[key]
    summary.update({"take": str(take_dir), "cameras": list(rig.names), "resumed_from": start})
    return summary


def _row_values(row: dict) -> dict:
    """A frames.csv row read back, as written again (the text of every field kept)."""
    return {k: v for k, v in row.items() if k not in ("frame", "time")}


def _complete_lines(path: Path) -> list[str]:
    """The lines of a text file that were completely written (ended by a newline)."""
    if not path.is_file():
        return []
    text = path.read_text(encoding="utf-8", errors="replace")
    lines = text.splitlines(keepends=True)
    return [ln for ln in lines if ln.endswith("\n")]


def _read_done(out_dir: Path):
    """The complete frames of an interrupted run: (frames (F,), q (F, nq), frames.csv rows).

    Only rows written to the end (a newline) in both q.csv and frames.csv count; keypoints
    are recomputed from q. The files are moved to ``out_dir/.resume/`` before they are
    written again, so an interruption while resuming loses nothing either. None when there is
    no run to resume.
    """
    backup = out_dir / ".resume"
    names = ("q.csv", "frames.csv", "keypoints.trc", "summary.json")

    def load(folder: Path):
        q_lines = _complete_lines(folder / "q.csv")
        f_lines = _complete_lines(folder / "frames.csv")
        if len(q_lines) < 1:
            return None
        header = next(csv.reader(q_lines[:1]))
        frames, qs = [], []
        for i, row in enumerate(csv.reader(q_lines[1:])):
            if len(row) != len(header):
                break
            try:
                values = [float(v) for v in row[2:]]
                frame = int(row[0])
            except ValueError:
                break
            if frame != i or not all(np.isfinite(values)):
                raise FormatError(f"{folder / 'q.csv'}: line {i + 2}: expected frame {i}, finite q")
            frames.append(frame)
            qs.append(values)
        rows = [r for r in csv.DictReader(f_lines) if r.get("flags") is not None and None not in r]
        n = min(len(qs), len(rows))
        return np.array(frames[:n], int), np.array(qs[:n], float).reshape(n, len(header) - 2), rows[:n]

    current = load(out_dir) if (out_dir / "q.csv").is_file() else None
    saved = load(backup) if backup.is_dir() else None
    if current is None and saved is None:
        return None
    if saved is not None and (current is None or len(saved[0]) >= len(current[0])):
        return saved  # a previous resume stopped while writing the frames again
    if backup.is_dir():
        shutil.rmtree(backup)
    backup.mkdir()
    for name in names:
        if (out_dir / name).is_file():
            os.replace(out_dir / name, backup / name)
    return current


def _check_resume(out_dir: Path, options: RunOptions) -> None:
    if not (out_dir / "body.urdf").is_file():
        raise TrackingError(f"{out_dir}: cannot resume, body.urdf is missing from the result folder")
    meta = out_dir / "run.json"
    if meta.is_file():
        saved = json.loads(meta.read_text()).get("options", {})
        now = _options_dict(options)
        diff = sorted(_diff_keys(saved, now))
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


class FramePrefetcher:
    """Reads frame i + 1 (images and masks, PNG or video decoding) in a background thread
    while frame i is being tracked: decoding releases the GIL, so it overlaps the fit.

    Frames are read tolerantly (``TakeFrames.read_available``): ``get`` returns the images,
    the masks (or None) and, per camera whose frame or mask is unreadable, the reason.
    """

    def __init__(self, take: TakeFrames, use_masks: bool = True):
        self.take = take
        self.use_masks = use_masks and any(take.has_masks(n) for n in take.cameras)
        self._pool = ThreadPoolExecutor(1)
        self._pending: dict[int, Future] = {}

    def _read(self, i: int):
        return self.take.read_available(i, masks=self.use_masks)

    def get(self, i: int, next_index: int | None = None):
        """(images, masks or None, problems) of frame i; starts reading ``next_index``."""
        future = self._pending.pop(i, None)
        result = future.result() if future is not None else self._read(i)
        if next_index is not None and next_index not in self._pending:
            self._pending[next_index] = self._pool.submit(self._read, next_index)
        return result.images, result.masks, result.problems

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def _rate(take_dir: Path) -> float:
    meta = Path(take_dir) / "take.json"
    if meta.is_file():
        return float(json.loads(meta.read_text()).get("rate", 30.0))
    return 30.0
