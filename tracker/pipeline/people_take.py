"""Track several people of a take into one result folder per person (``tracker track
--max-people N`` with N > 1).

Each person gets ``<out>/person_NN/`` with what a single-person run writes (q.csv, frames.csv,
keypoints.trc, summary.json, body.urdf, calibration.toml, run.json) and the exports of
``tracker export`` (markers.trc, markers.c3d, motion.mot, motion.bvh, body.osim); ``<out>/
people.json`` lists the people, their frame spans, views and association quality, and
``<out>/<take>_P<n>_<first>-<last>.trc`` is each person's markers.trc under Pose2Sim's
multi-person name (docs/formats.md, "Several people").

The people come from one ``--init`` TRC each (numbered in their order; blank rows where the
person is absent), or without them are found in the images (``tracker.track.people_start``,
every ``PeopleOptions.detect_every`` frames). A person starts in the first frame where its pose
(its TRC's, or its triangulation's) lies on foreground no tracked person explains in
``PeopleOptions.min_views`` views or more; it ends in the first frame in which fewer views show
it, and starts again, with the same number and folder, when it is seen again (its TRC, or a
pelvis near where it was last tracked). The silhouettes are the take's masks, background
subtraction's foreground, or on video the union of the segmenter's detected people, whose
keypoints then feed each person's keypoint term (``tracker.track.people_keypoints``). The frame
loop is ``tracker.track.people``; the outputs ``tracker.pipeline.people_outputs``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tracker.body.body import Body
from tracker.camera.rig import Rig
from tracker.errors import OptionError, TrackingError
from tracker.evidence.builder import EvidenceBuilder
from tracker.evidence.roi import Roi
from tracker.evidence.silhouette import clean_mask
from tracker.ik.start import initial_pose_from_trc
from tracker.io.prefetch import FramePrefetcher
from tracker.io.result_folder import hold_result_folder
from tracker.io.results import ResultWriter
from tracker.io.take import open_take
from tracker.io.trc import read_trc
from tracker.pipeline.options import RunOptions, silhouette_source
from tracker.pipeline.people_outputs import (
    clear_people,
    person_writer,
    write_people,
)
from tracker.track.checks import capture_counts
from tracker.track.people import PeopleOptions, PeopleStep, depth_maps, unexplained_cover, views_shown
from tracker.track.people_keypoints import assign_keypoints
from tracker.track.segmenter_loop import predicted_keypoints, tracker_options_for
from tracker.track.tracker import Tracker

#: Detections per view beyond ``max_people`` (measured on Demo_MultiPerson, whose third person
#: stands in the back of two views: the subject 84 mm from the single-person run with 1, 91
#: mm with 0; docs/results.md).
EXTRA_DETECTIONS = 1
#: A detection is a person's in a view when its keypoints lie within this fraction of the
#: image height of the person's predicted keypoints (median).
KEYPOINT_MATCH = 0.08


class NobodyFound(TrackingError):
    """No person of a take was seen in enough views in any frame."""


@dataclass(eq=False)
class _Person:
    """One person of the run: where it comes from, its body, and while tracked its tracker."""

    number: int
    source: str  # "init": the --init TRC; "detected": found in the images
    body: Body
    trc_path: Path | None = None
    pelvis: np.ndarray | None = None  # (F,) bool: frames where the TRC gives RHip and LHip
    pelvis_world: np.ndarray | None = None  # (F, 3) their midpoint, metres (NaN where not given)
    tracker: Tracker | None = None
    writer: ResultWriter | None = None
    spans: list = field(default_factory=list)  # [first, last] frames of each tracked stretch
    views: dict = field(default_factory=dict)  # camera -> frames in which it showed the person
    cover: list = field(default_factory=list)  # start frames' mean unexplained cover
    errors_px: list = field(default_factory=list)  # detected starts: triangulation error, px
    last_root: np.ndarray | None = None
    jumps_m: list = field(default_factory=list)  # root distance across each gap, metres
    outcomes: list = field(default_factory=list)


def track_people(
    take_dir,
    out_dir,
    *,
    init_trcs: list,
    max_people: int,
    body: Body | None = None,
    options: RunOptions | None = None,
    people_options: PeopleOptions | None = None,
    frames: int | None = None,
    force: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Track up to ``max_people`` people of a take (module docstring); returns people.json's
    content.

    Args:
        take_dir: the take folder.
        out_dir: the result folder (one person_NN folder per person, people.json).
        init_trcs: one TRC per person (``--init``), numbering them.
        max_people: N >= 1, at least ``len(init_trcs)``.
        body: the body every person starts from (default: the shipped model), scaled to each
            person's TRC unless ``options.scale`` is False.
        options: run settings (masks or background subtraction; no shape calibration yet).
        people_options: the several-people settings.
        frames: track only the first ``frames`` frames.
        force: first remove the person_NN folders and people.json an earlier run left there.
        progress: called after every frame with (frames done, total frames).

    Raises:
        OptionError: a bad ``max_people`` or ``frames``, more TRCs than ``max_people``.
        NobodyFound: no person was seen in ``people_options.min_views`` views in any frame.
        TrackingError: no TRC given, a silhouette source other than masks or background.
    """
    options = options or RunOptions()
    people_options = people_options or PeopleOptions()
    if isinstance(max_people, bool) or int(max_people) != max_people or max_people < 1:
        raise OptionError("--max-people", "a whole number >= 1", max_people)
    if frames is not None and not (int(frames) == frames and frames >= 1):
        raise OptionError("frames", "an integer >= 1", frames)
    init_trcs = list(init_trcs or [])
    if len(init_trcs) > max_people:
        raise OptionError(
            "--max-people", f"at least the number of --init files ({len(init_trcs)})", max_people
        )
    take_dir, out_dir = Path(take_dir), Path(out_dir)
    with open_take(take_dir, options.image_scale, rate=options.rate, cameras=options.cameras,
                   camera_map=options.camera_map) as opened, hold_result_folder(out_dir):  # fmt: skip
        take, rig, work_rig = opened.take, opened.take.rig, opened.rig
        if opened.frames.cameras != rig.names:
            rig = Rig(tuple(rig[n] for n in opened.frames.cameras))
            work_rig = Rig(tuple(work_rig[n] for n in opened.frames.cameras))
        if len(rig) < 2:
            raise TrackingError(
                f"{take_dir}: tracking needs at least two cameras, the calibration has {len(rig)}"
            )
        video = (take_dir / "videos").is_dir()
        source = silhouette_source(opened.frames, options.silhouettes, video, options.use_masks)
        if source not in ("masks", "background", "segmenter"):
            raise TrackingError(
                f"{take_dir}: tracking several people needs masks, background subtraction or the "
                f"segmenter (--silhouettes masks|background|segmenter), not {source!r}"
            )
        n_total = take.n_frames if frames is None else min(int(frames), take.n_frames)
        if force:
            clear_people(out_dir)
        persons = [_start_file(k, Path(p), body, options, take.n_frames) for k, p in enumerate(init_trcs)]
        finder = (
            None if init_trcs and source != "segmenter" else _Finder(body or Body.from_urdf(), max_people)
        )
        if finder is not None:
            finder.find = not init_trcs  # with --init files the segmenter only makes the masks
        try:
            return _run(opened, rig, work_rig, persons, out_dir, options, people_options, source, n_total,
                        take.frame_rate.hz, progress, finder)  # fmt: skip
        finally:
            if finder is not None:
                finder.close()


def _start_file(number: int, path: Path, body: Body | None, options: RunOptions, n_frames: int) -> _Person:
    """The person of one --init TRC: its (scaled) body and the frames it can start in."""
    trc = read_trc(path, up=options.init_up, flag="--init-up")
    names = list(trc.names)
    if "RHip" not in names or "LHip" not in names:
        raise TrackingError(f"{path}: person {number}'s --init TRC needs RHip and LHip")
    hips = trc.points[:n_frames, [names.index("RHip"), names.index("LHip")]]  # (F, 2, 3)
    hips = np.concatenate([hips, np.full((max(0, n_frames - len(hips)), 2, 3), np.nan)])
    pelvis = np.all(np.isfinite(hips), axis=(1, 2))
    if not pelvis.any():
        raise TrackingError(f"{path}: person {number}'s --init TRC has no frame with both RHip and LHip")
    first = int(np.argmax(pelvis))
    scaled, _ = initial_pose_from_trc(body or Body.from_urdf(), path, scale=options.scale, frame=first,
                                      up=options.init_up, skip_sparse_frames=True)  # fmt: skip
    return _Person(number, "init", scaled, path, pelvis, hips.mean(axis=1))


def _unions(builder: EvidenceBuilder | None, images: dict, masks: dict | None, rig: Rig) -> dict:
    """Per camera, the (H, W) uint8 mask of everybody: the take's mask, else the background
    model's foreground over the whole image (cleaned as the single-person evidence is)."""
    out = {}
    for name, image in images.items():
        if masks and name in masks and masks[name] is not None:
            out[name] = masks[name]
        elif builder is not None and name in builder.backgrounds:
            size = (image.shape[1], image.shape[0])
            foreground = builder.backgrounds[name].segment(image, Roi.full(size))
            out[name] = clean_mask(foreground, builder.options.silhouette)
    return out


def _union_of(detections: list, image: np.ndarray) -> np.ndarray:
    """(H, W) uint8 {0, 255}: the union of the detected people's masks on ``image``."""
    size = (image.shape[1], image.shape[0])
    out = np.zeros((size[1], size[0]), np.uint8)
    for d in detections:
        out |= d.full_mask(size)
    return out


def _run(
    opened,
    rig,
    work_rig,
    persons,
    out_dir,
    options,
    people_options,
    source,
    n_total,
    rate,
    progress,
    finder=None,
) -> dict:
    take = opened.frames
    builder = None
    if source == "background":
        builder = EvidenceBuilder.from_take(take, options.evidence, workers=1, use_masks=False)
    reader = FramePrefetcher(take, use_masks=source == "masks", stop=n_total, threads=options.workers)
    step = PeopleStep(work_rig, options.evidence, people_options)
    tracker_options = tracker_options_for(options.tracker, source)
    wall0 = time.perf_counter()
    try:
        for i in range(n_total):
            images, masks, bad = reader.get(i, next_index=i + 1 if i + 1 < n_total else None)
            good = {n: im for n, im in images.items() if n not in bad}
            detections = finder.detect(good) if source == "segmenter" else None
            if detections is not None:  # everybody the segmenter found
                unions = {n: _union_of(d, good[n]) for n, d in detections.items()}
            else:
                unions = _unions(
                    builder, good, masks and {n: m for n, m in masks.items() if n not in bad}, work_rig
                )
            start = (i, step, unions, people_options, tracker_options, out_dir, rig, options, rate)
            _start_people(persons, *start)
            if finder is not None and finder.find and i % people_options.detect_every == 0:
                finder.start(persons, good, *start, detections=detections)
            active = [p for p in persons if p.tracker is not None]
            if active:  # drawn where the images show nobody: gone before this frame's fit
                seen = step.views_seen(
                    [p.tracker for p in active], [p.tracker.predict() for p in active], unions
                )
                for p, n in zip(active, seen, strict=True):
                    if n < people_options.min_views:
                        p.tracker = None
                active = [p for p in active if p.tracker is not None]
            keypoints = None
            if detections is not None:  # each person its own detection per view
                predicted = [predicted_keypoints(p.tracker, work_rig, p.tracker.predict()) for p in active]
                keypoints = assign_keypoints(
                    predicted, detections, KEYPOINT_MATCH * work_rig.cameras[0].height
                )
            outcomes, evidence, _ = step.step(i, [p.tracker for p in active], good, unions, keypoints)
            for p, outcome, ev in zip(active, outcomes, evidence, strict=True):
                shown = [n for n, e in ev.items() if views_shown({n: e}, people_options.min_view_pixels)]
                if len(shown) < people_options.min_views:  # gone: the frame is not this person's
                    p.tracker = None
                    continue
                p.writer.write(outcome.frame, outcome.q, outcome.keypoints, outcome.diagnostics())
                p.outcomes.append(outcome)
                for n in shown:
                    p.views[n] = p.views.get(n, 0) + 1
                if p.spans and p.spans[-1][1] == i - 1:
                    p.spans[-1][1] = i
                else:
                    p.spans.append([i, i])
                p.last_root = outcome.q[:3].copy()
            if progress is not None:
                progress(i + 1, n_total)
    finally:
        reader.close()
        if builder is not None:
            builder.close()
        for p in persons:
            if p.writer is not None:
                p.writer.close()
    wall = time.perf_counter() - wall0
    if not any(p.spans for p in persons):
        who = (f"any of the {len(persons)} --init people lie on foreground" if finder is None else
               f"{people_options.min_views} views agree on a detected person on foreground (every "
               f"{people_options.detect_every} frames)")  # fmt: skip
        raise NobodyFound(
            f"{opened.take.path}: nobody found: in none of the {n_total} frames did {who} in "
            f"{people_options.min_views} or more views (cameras {', '.join(work_rig.names)})"
        )
    return write_people(persons, out_dir, opened.take.path, work_rig, n_total, wall, options, people_options)


def _start_people(
    persons, i, step, unions, people_options, tracker_options, out_dir, full_rig, options, rate
) -> None:
    """Start every waiting person whose TRC pose at frame i is seen in enough views."""
    waiting = [p for p in persons if p.tracker is None and p.pelvis is not None and p.pelvis[i]]
    if not waiting:
        return
    tracked = [p for p in persons if p.tracker is not None]
    rig = step.rig
    tracked_depths = step.depths([p.tracker for p in tracked], [p.tracker.predict() for p in tracked])
    for p in waiting:
        if capture_counts(rig, p.pelvis_world[i][None])[0] < people_options.min_views:  # no IK for nothing
            continue
        _, q = initial_pose_from_trc(p.body, p.trc_path, scale=False, frame=i, up=options.init_up)
        tracker = Tracker(p.body, rig, q, tracker_options)
        own = depth_maps([tracker], [q], rig)[0]
        cover = unexplained_cover(own, unions, tracked_depths, rig)
        if np.count_nonzero(cover >= people_options.start_cover) < people_options.min_views:
            continue
        _begin(p, tracker, cover, out_dir, full_rig, options, rate)
        tracked.append(p)
        tracked_depths.append(own)


def _begin(p: _Person, tracker: Tracker, cover: np.ndarray, out_dir, full_rig, options, rate) -> None:
    """Person p is tracked from now on by ``tracker`` (its folder made the first time)."""
    if p.writer is None:
        p.writer = person_writer(out_dir, p, full_rig, options, rate)
    elif p.last_root is not None:  # identity across a gap: how far the root moved
        p.jumps_m.append(float(np.linalg.norm(tracker.predict()[:3] - p.last_root)))
    p.tracker = tracker
    p.cover.append(float(np.mean(cover[cover > 0])) if np.any(cover > 0) else 0.0)


class _Finder:
    """The people of a take without start files: found in the images
    (``tracker.track.people_start``) every ``PeopleOptions.detect_every`` frames."""

    def __init__(self, body: Body, max_people: int):
        from tracker.evidence import segmenter as seg

        if not seg.available():
            raise TrackingError(
                "track --max-people: no --init TRCs, and finding the people needs the person segmenter: "
                f"{seg.INSTALL_HINT}"
            )
        self.model = seg.MediaPipeSegmenter()
        self.body = body
        self.max_people = max_people
        self.find = True

    def detect(self, images: dict) -> dict:
        """Per camera, the people the segmenter finds in its image (``max_people`` +
        ``EXTRA_DETECTIONS`` at most: a bystander found first must not leave a tracked person
        out of the masks)."""
        n = self.max_people + EXTRA_DETECTIONS
        return {name: self.model.detect_people(image, n) for name, image in images.items()}

    def start(self, persons, images, i, step, unions, people_options, tracker_options, out_dir, full_rig,
              options, rate, detections=None) -> None:  # fmt: skip
        """Start the people of frame i not tracked yet: known ones (near where one who left was
        last tracked) under their number, new ones under the next, up to ``max_people``."""
        from tracker.track.people_start import body_and_pose, find_people, nearest

        active = [p for p in persons if p.tracker is not None]
        if len(active) >= self.max_people:
            return
        rig, o = step.rig, people_options
        tracked = [p.tracker.predict() for p in active]
        depths = step.depths([p.tracker for p in active], tracked)
        pelvises = [q[:3] for q in tracked]
        for found in find_people(rig, images, self.model, self.body, self.max_people, detections):
            if nearest(found.pelvis, pelvises, o.same_person_m) is not None:
                continue
            gone = [p for p in persons if p.tracker is None and p.last_root is not None]
            k = nearest(found.pelvis, [p.last_root for p in gone], o.reidentify_m)
            if k is None and len(persons) >= self.max_people:
                continue
            body, q = body_and_pose(self.body, found, gone[k].body if k is not None else None)
            tracker = Tracker(body, rig, q, tracker_options)
            own = depth_maps([tracker], [q], rig)[0]
            cover = unexplained_cover(own, unions, depths, rig)
            if np.count_nonzero(cover >= o.start_cover) < o.min_views:
                continue
            if k is not None:
                p = gone[k]
            else:
                p = _Person(len(persons), "detected", body)
                persons.append(p)
            _begin(p, tracker, cover, out_dir, full_rig, options, rate)
            p.errors_px.append(found.error_px)
            pelvises.append(q[:3])
            depths.append(own)
            if sum(1 for p in persons if p.tracker is not None) >= self.max_people:
                return

    def close(self) -> None:
        self.model.close()
