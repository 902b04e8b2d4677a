"""The frame loop of one run: the opened take's frames through the tracker into the result
folder, frame by frame (``tracker track``'s inner loop).

``TrackRun`` holds what a run has opened and decided before its first frame (the take, the
cameras, the body and its first pose, the options, what is resumed); ``run_frames`` tracks it,
reading the frames ahead (``tracker.io.prefetch``) and building its evidence (the look-ahead,
``tracker.evidence.lookahead``) beside frame i's fit.
"""

from __future__ import annotations

import shutil
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from tracker.body.body import Body
from tracker.camera.rig import Rig
from tracker.evidence.builder import EvidenceBuilder
from tracker.evidence.evidence import Evidence
from tracker.evidence.lookahead import EvidenceAhead
from tracker.evidence.roi import Roi
from tracker.io.prefetch import FramePrefetcher
from tracker.io.results import ResultWriter, row_values
from tracker.io.take import OpenTake
from tracker.pipeline.options import RunOptions
from tracker.track.record import FrameOutcome, summarise
from tracker.track.segmenter_loop import close_segmenter_models, segmenter_models, tracker_options_for
from tracker.track.segmenter_loop import predicted_keypoints as _predicted_keypoints
from tracker.track.tracker import Tracker


@dataclass(frozen=True, eq=False)
class TrackRun:
    """One run of the frame loop, as ``track_take`` prepared it.

    Attributes:
        opened: the take, open at the processing scale (its frames are read from here).
        rig: the cameras tracked, at the processing scale (those with frames).
        body: the subject's body, as read back from the result's body.urdf.
        q0: (nq,) the first frame's configuration.
        out_dir: the result folder.
        options: the run's settings.
        n_total: frames to track (from frame 0).
        rate_hz: the take's frame rate, Hz.
        source: the silhouette source ("masks", "background", "temporal" or "segmenter").
        done: (frames, qs, rows) of a resumed run's complete frames, or None.
        segmenters: the segmenter's (models, trackers) when ``source`` is "segmenter".
        progress: called after every frame with (outcome, n_total).
    """

    opened: OpenTake
    rig: Rig
    body: Body
    q0: np.ndarray
    out_dir: Path
    options: RunOptions
    n_total: int
    rate_hz: float
    source: str = "temporal"
    done: tuple | None = None
    segmenters: tuple | None = None
    progress: Callable[[FrameOutcome, int], None] | None = None


def run_frames(run: TrackRun) -> dict:
    """Track ``run``'s frames into its result folder; the run's summary (summary.json)."""
    take, rig, body, q0, out_dir = run.opened.frames, run.rig, run.body, run.q0, run.out_dir
    options, n_total, done, progress = run.options, run.n_total, run.done, run.progress
    take_dir, rate, source, image_scale = run.opened.take.path, run.rate_hz, run.source, run.opened.scale
    segmenters = run.segmenters
    own = None  # segmenter models made here (not the run's): closed here
    mask_model = None  # the light mask model (``RunOptions.keypoints_every``), made and closed here
    tracker = Tracker(body, rig, q0, tracker_options_for(options.tracker, source))
    if source == "segmenter":
        from tracker.evidence.segmented import SegmenterEvidence

        if segmenters is None:
            segmenters = own = segmenter_models(options, rig.names)
        models, trackers = segmenters
        if options.keypoints_every > 1:
            from tracker.evidence.mask_segmenter import MediaPipeMaskSegmenter

            mask_model = MediaPipeMaskSegmenter()
        builder = SegmenterEvidence(
            models,
            options.evidence,
            workers=options.workers,
            trackers=trackers,
            mask_model=mask_model,
            keypoints_every=options.keypoints_every,
        )
    else:
        builder = EvidenceBuilder.from_take(
            take, options.evidence, workers=options.workers, use_masks=source == "masks"
        )
    use_masks = source == "masks"
    # as many reading threads as evidence workers (the cores): one per camera was slower on 2 cores
    reader = FramePrefetcher(take, use_masks=use_masks, stop=n_total, threads=options.workers)
    ahead = None  # made inside the try below: if it cannot start, the finally closes the rest
    # masks / background: the regions always come from the two-frame rule of EvidenceAhead,
    # built beside the fit (a thread or a process) or, off, when the frame asks: the same
    # results either way. The segmenter's detections ahead are an option (they change results).
    look_ahead_on = source != "segmenter" or bool(options.look_ahead)
    backup = out_dir / ".resume"
    writer = ResultWriter(out_dir, body.joint_names, body.keypoint_names, rate)
    start = 0
    wall0 = time.perf_counter()
    warned: set[str] = set()
    detections = _detection_writer(out_dir, done, n_total) if source == "segmenter" else None
    accepted: dict = {}
    summary = None  # the final one; until then, the finally writes the frames so far
    replay_from = None  # resumed with video-mode segmenters: their detections replayed from here

    def look_ahead(j: int) -> None:
        """Frame j's segmenter detections (``SegmenterEvidence.lookahead``) or evidence
        (``EvidenceAhead``), started now around the prediction two frames ahead."""
        q2 = tracker.predict(steps=2)

        def images():
            frame_images, _, bad = reader.peek(j)
            return {n: im for n, im in frame_images.items() if n not in bad}

        def inputs():
            frame_images, masks, bad = reader.peek(j)
            good = {n: im for n, im in frame_images.items() if n not in bad}
            return good, masks and {n: m for n, m in masks.items() if n not in bad}

        if ahead is not None:
            ahead.start(j, inputs, tracker.predicted_boxes(q2))
        else:
            builder.lookahead(j, images, tracker.predicted_boxes(q2), _predicted_keypoints(tracker, rig, q2))

    try:
        if source != "segmenter":
            threaded = options.workers > 1 and options.look_ahead is not False
            ahead = EvidenceAhead(builder, threaded=threaded, process=options.evidence_process)
        if done is not None:
            frames_done, qs, rows = done
            start = min(len(frames_done), n_total)
            for i in range(start):
                writer.write(int(frames_done[i]), qs[i], body.keypoints(qs[i]), row_values(rows[i]))
            if source == "segmenter" and getattr(builder, "trackers", None) and 0 < start < n_total:
                from tracker.evidence.segmented import key_frame

                # video-mode models: their state is that of their calls since the last key frame,
                # made again below (with the look-ahead, from frame start - 1 at least)
                replay_from = min(key_frame(start), start - 1 if look_ahead_on else start)
                tracker.restore(qs[:replay_from], writer.records[:replay_from])
            elif look_ahead_on and 0 < start < n_total:
                # the look-ahead detections of frame `start`, as the unbroken run made them
                # at frame start - 1 (from the state after start - 2): --resume stays exact
                tracker.restore(qs[: start - 1], writer.records[: start - 1])
                if not tracker.coasting:
                    look_ahead(start)
                tracker.restore(qs[start - 1 : start], writer.records[start - 1 : start])
            else:
                tracker.restore(qs[:start], writer.records[:start])
            if backup.is_dir():
                shutil.rmtree(backup)
        problems: dict[str, str] = {}
        empty: list[str] = []

        def evidence_fn(i, boxes):
            images, masks, bad = reader.get(i, next_index=i + 1 if i + 1 < n_total else None)
            problems.clear()
            problems.update(bad)
            good = {n: im for n, im in images.items() if n not in bad}
            kept_masks = masks and {n: m for n, m in masks.items() if n not in bad}
            if source == "segmenter":
                predicted = _predicted_keypoints(tracker, rig, tracker.predict()) if boxes else None
                evidence = builder.frame(good, boxes, predicted, index=i)
                if look_ahead_on and boxes and i + 1 < n_total:
                    look_ahead(i + 1)  # runs beside this frame's fit
            elif ahead is not None:  # the look-ahead's evidence where it holds the boxes
                evidence = ahead.frame(i, good, boxes, kept_masks)
                if boxes and i + 1 < n_total:
                    look_ahead(i + 1)  # built beside this frame's fit
            else:  # EvidenceFn: boxes None = no prediction, every camera's whole image
                evidence = builder.frame(good, boxes, kept_masks, skip_unboxed=True)
            for name in bad:
                # frames past a camera's last one: opening the take warned (TakeFrames)
                stopped = i >= getattr(take, "frame_counts", {}).get(name, n_total)
                if name not in warned and not stopped:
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
            accepted.clear()
            accepted.update(
                {n: e.keypoints for n, e in evidence.items() if not e.empty and e.keypoints is not None}
            )
            return evidence

        for j in range(start if replay_from is None else replay_from, start):
            # frame j's evidence as the unbroken run built it (the same boxes, the same calls
            # of the video-mode models, the same look-ahead), the fit read back from q.csv
            evidence_fn(j, None if tracker.coasting else tracker.predicted_boxes(tracker.predict()))
            tracker.restore(qs[j : j + 1], writer.records[j : j + 1])
        for i in range(start, n_total):
            outcome = tracker.step(i, evidence_fn)
            notes = tuple(f"dropped:{name}" for name in rig.names if name in problems)
            notes += tuple(f"empty:{name}" for name in rig.names if name in empty)
            notes += ("lost_view",) if empty else ()
            if notes:
                outcome = replace(outcome, flags=outcome.flags + notes)
            writer.write(outcome.frame, outcome.q, outcome.keypoints, outcome.diagnostics())
            if detections is not None:
                for name in rig.names:
                    if name in accepted:
                        kp = accepted[name].scaled(1.0 / image_scale)
                        detections.write(outcome.frame, name, kp.pixels, kp.confidence)
            if progress is not None:
                progress(outcome, n_total)
            if (i + 1) % SUMMARY_EVERY == 0:
                writer.write_summary(
                    _summary(writer, time.perf_counter() - wall0, take_dir, rig, start, tracker)
                )
        summary = _summary(writer, time.perf_counter() - wall0, take_dir, rig, start, tracker)
        writer.write_summary(summary)
    finally:
        if summary is None and writer.records:  # interrupted (Ctrl-C) or failed: the frames so far
            try:
                first = min(start, len(writer.records))
                writer.write_summary(
                    _summary(writer, time.perf_counter() - wall0, take_dir, rig, first, tracker)
                )
            except OSError:  # the error in flight says more than this one
                pass
        if ahead is not None:
            ahead.close()
        reader.close()
        writer.close()
        builder.close()
        close_segmenter_models(own)
        if mask_model is not None:
            mask_model.close()
        if detections is not None:
            detections.close()
    return summary


def _detection_writer(out_dir: Path, done, n_total: int):
    """keypoints2d.csv's writer; on resume, the rows of the frames kept are written again."""
    from tracker.io.detections import FILENAME, DetectionWriter, read_detections

    kept = {}
    if done is not None and (out_dir / FILENAME).is_file():
        start = min(len(done[0]), n_total)
        kept = {k: v for k, v in read_detections(out_dir / FILENAME).items() if k[0] < start}
    writer = DetectionWriter(out_dir)
    for (frame, camera), (pixels, conf) in sorted(kept.items()):
        writer.write(frame, camera, pixels, conf)
    return writer


def _silhouette_fault(reason: str) -> bool:
    """True for a view without evidence because of its image (not its predicted box)."""
    return reason.startswith(("silhouette", "blank"))


#: summary.json is rewritten every this many frames (and at the end).
SUMMARY_EVERY = 50


def _summary(writer: ResultWriter, wall_s: float, take_dir, rig: Rig, start: int, tracker) -> dict:
    from tracker.track.floor import whole_take_mismatch

    records = writer.records
    summary = summarise(records[start:], wall_s)  # timings and fps: this call's frames only
    totals = summarise(records)
    for key in ("frames", "flagged_frames", "flags", "flag_counts", "median_iterations",
                "mean_iterations", "rms_px_mean", "rms_px_median"):  # fmt: skip
        summary[key] = totals[key]
    summary.update({"take": str(take_dir), "cameras": list(rig.names), "resumed_from": start})
    o = tracker.options
    trigger = o.limbs.trigger_for(max(c.height for c in tracker.rig.cameras)) if o.limbs else None
    mismatch = whole_take_mismatch(records, o.unexplained_max or None, trigger)
    if mismatch is not None:
        summary["model_mismatch"] = mismatch
    return summary
