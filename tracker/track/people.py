"""Several people in one take: one ``Tracker`` each, sharing every view's evidence by depth order.

Per frame and view, each person's body is drawn at its current pose with its depth
(``tracker.contours.depth_order.body_depth``). For person p, the pixels where another body lies
in front of p's (``nearer_others``: also every other body's pixels where p is not predicted)
are taken out of the view's union silhouette before p's edges and chamfer map are built, and
they become p's ``Evidence.hidden``: p's contour points on them do not count in the fit
(model->image), and the outline they cut and the silhouette comparisons leave them out
(image->model: the "unexplained" test, the lost-limb search, the silhouette term).

Each person is solved on its own (``Tracker.step``); there is no joint system. The masks are
first drawn at the predicted poses; the people are then tracked one after the other, the least
hidden first, and the masks of those still to track are drawn again from the fits made
(``PeopleOptions.ordered``): where two people overlap in a view, the one behind is fitted with
masks drawn from the fit of the one in front. Before that, the people that overlap in some view
are fitted quickly once and the masks drawn from those fits (``PeopleOptions.passes``: 2).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from tracker.camera.rig import Rig
from tracker.contours.depth_order import body_depth, nearer_others
from tracker.errors import OptionError
from tracker.evidence.builder import build_evidence
from tracker.evidence.evidence import Evidence, EvidenceOptions
from tracker.evidence.keypoints2d import Keypoints2D
from tracker.evidence.roi import Roi
from tracker.fit.solver import FrameSolver
from tracker.track.record import FrameOutcome
from tracker.track.tracker import Tracker


@dataclass(frozen=True)
class PeopleOptions:
    """Settings of the several-people loop.

    Attributes:
        passes: mask drawings before the people are tracked: 1, from the predicted poses; k,
            the people that overlap in some view are also fitted k - 1 times quickly first
            (``PeopleStep.step``), the masks drawn again from each fit. With ``ordered`` the
            masks are drawn once more for each person after the first anyway.
        grow_px: pixels by which another person's region is grown before it is taken out of a
            person's silhouette (the predictions' error), and by which a person's own depth is
            carried past its outline.
        min_views: a person is tracked in a frame when at least this many views show it
            (``min_view_pixels`` of its own silhouette); it starts when first seen so, and ends
            when it is not.
        min_view_pixels: pixels of a person's own silhouette that make a view count.
        quick_iter: iteration cap of the quick fits that redraw the masks.
        detect_every: without start files, people are looked for (detected and triangulated,
            ``tracker.track.people_start``) every this many frames while fewer than the most
            allowed are tracked.
        same_person_m: a triangulated pelvis this near a tracked person's predicted one is
            that person, metres.
        reidentify_m: a new person whose pelvis is this near where a person who left was last
            tracked is that person again (same number), metres.
        ordered: track the people of a frame in order, the least hidden first, each one's
            masks drawn from the fits of those before it (False: all from the last drawing).
        hidden_pixels: two people overlap in a view when at least this many pixels are
            drawn for both.
        start_cover: a not-yet-tracked person is seen in a view when this fraction of its
            predicted silhouette lies on foreground no tracked person explains.
        keep_cover: a tracked person is still seen in a view when this fraction of its
            predicted silhouette (where no nearer body hides it) lies on foreground
            (``PeopleStep.views_seen``); seen in fewer than ``min_views``, it has left.
    """

    passes: int = 2
    grow_px: int = 3
    min_views: int = 2
    min_view_pixels: int = 50
    hidden_pixels: int = 20
    start_cover: float = 0.5
    keep_cover: float = 0.3
    quick_iter: int = 10
    ordered: bool = True
    detect_every: int = 5
    same_person_m: float = 0.4
    reidentify_m: float = 1.0

    def __post_init__(self):
        for name, low in (("passes", 1), ("grow_px", 0), ("min_views", 2), ("min_view_pixels", 1),
                          ("hidden_pixels", 1), ("quick_iter", 1), ("detect_every", 1)):  # fmt: skip
            value = getattr(self, name)
            if int(value) != value or value < low:
                raise OptionError(f"PeopleOptions.{name}", f"a whole number >= {low}", value)
        for name in ("same_person_m", "reidentify_m"):
            if not (getattr(self, name) > 0 and np.isfinite(getattr(self, name))):
                raise OptionError(f"PeopleOptions.{name}", "a distance in metres > 0", getattr(self, name))
        for name in ("start_cover", "keep_cover"):
            if not 0 < getattr(self, name) <= 1:
                raise OptionError(f"PeopleOptions.{name}", "a fraction in (0, 1]", getattr(self, name))


def depth_maps(trackers: Sequence[Tracker], qs: Sequence[np.ndarray], rig: Rig) -> list[list[np.ndarray]]:
    """Per person, per camera of ``rig``, the (H, W) float32 ``body_depth`` at ``qs[p]``."""
    return [[body_depth(t.body, q, cam) for cam in rig.cameras] for t, q in zip(trackers, qs, strict=True)]


def hidden_masks(depths: list[list[np.ndarray]], grow_px: int) -> list[list[np.ndarray]]:
    """Per person, per camera, the (H, W) bool pixels of the other bodies in front of it."""
    n_cams = len(depths[0]) if depths else 0
    return [
        [nearer_others([d[j] for d in depths], p, grow_px) for j in range(n_cams)] for p in range(len(depths))
    ]


def hidden_counts(depths: list[list[np.ndarray]], hidden: list[list[np.ndarray]]) -> np.ndarray:
    """(P, J) int: per person and camera, its drawn pixels that lie behind another body."""
    return np.array([[int(np.count_nonzero(np.isfinite(d) & h)) for d, h in zip(dp, hp, strict=True)]
                     for dp, hp in zip(depths, hidden, strict=True)]).reshape(len(depths), -1)  # fmt: skip


def overlapping(depths: list[list[np.ndarray]], min_pixels: int) -> list[int]:
    """The people whose drawn bodies overlap another's by at least ``min_pixels`` pixels in
    some camera (``depths``: per person, per camera, ``body_depth``)."""
    drawn = [[np.isfinite(d) for d in dp] for dp in depths]
    out = set()
    for j in range(len(depths[0]) if depths else 0):
        for a in range(len(depths)):
            for b in range(a + 1, len(depths)):
                if np.count_nonzero(drawn[a][j] & drawn[b][j]) >= min_pixels:
                    out.update((a, b))
    return sorted(out)


def person_evidence(
    image: np.ndarray,
    union: np.ndarray,
    hidden: np.ndarray,
    bbox,
    options: EvidenceOptions,
    camera: str,
) -> Evidence:
    """One person's evidence in one view: the union silhouette without ``hidden``.

    Args:
        image: (H, W) or (H, W, 3) uint8 image.
        union: (H, W) uint8 mask of everybody, nonzero = a person.
        hidden: (H, W) bool, another person in front (``hidden_masks``).
        bbox: the person's predicted box (x0, y0, x1, y1) pixels, or None: the whole image.
        options: evidence settings.
        camera: camera name (messages).
    """
    mask = np.where(hidden, 0, union).astype(np.uint8)
    ev = build_evidence(image, mask, bbox, options, camera)
    crop = hidden[ev.roi.slices]
    if not crop.any():
        return ev
    return replace(ev, hidden=np.ascontiguousarray(crop))


def views_shown(evidence: Mapping[str, Evidence], min_pixels: int) -> int:
    """Views whose evidence holds at least ``min_pixels`` silhouette pixels."""
    return sum(1 for e in evidence.values() if not e.empty and cv2.countNonZero(e.silhouette) >= min_pixels)


def unexplained_cover(
    candidate_depth: Sequence[np.ndarray],
    unions: Mapping[str, np.ndarray],
    tracked: Sequence[Sequence[np.ndarray]],
    rig: Rig,
) -> np.ndarray:
    """(J,) per camera, the fraction of a candidate's drawn pixels (``candidate_depth``, per
    camera) on foreground that no tracked person's drawn body (``tracked[p][j]``) covers; 0
    where the candidate is not drawn or the camera has no mask."""
    out = np.zeros(len(rig))
    for j, name in enumerate(rig.names):
        own = np.isfinite(candidate_depth[j])
        n = int(np.count_nonzero(own))
        if n == 0 or name not in unions:
            continue
        free = unions[name] > 0
        for d in tracked:
            free &= ~np.isfinite(d[j])
        out[j] = np.count_nonzero(own & free) / n
    return out


class PeopleStep:
    """One frame of several people's trackers (module docstring).

    Args:
        rig: the cameras (the trackers' rig, at the processing scale).
        evidence: evidence settings.
        options: the several-people settings.
    """

    def __init__(
        self, rig: Rig, evidence: EvidenceOptions | None = None, options: PeopleOptions | None = None
    ):
        self.rig = rig
        self.evidence = evidence or EvidenceOptions()
        self.options = options or PeopleOptions()
        self._keypoints = None  # the frame's detected keypoints per person (``step``)
        self._quick_solvers: dict = {}  # id of a tracker's solver -> its quick FrameSolver
        self._drawn: dict = {}  # (body id, q bytes) -> per camera depth: the last frame's drawings

    def depths(self, trackers: Sequence[Tracker], qs: Sequence[np.ndarray]) -> list[list[np.ndarray]]:
        """``depth_maps`` of ``trackers`` at ``qs``, each body and pose drawn once (the
        presence test, the start test and the step of a frame draw the same predictions)."""
        keys = [(id(t.body), np.asarray(q, float).tobytes()) for t, q in zip(trackers, qs, strict=True)]
        drawn = {k: self._drawn[k] for k in keys if k in self._drawn}
        for k, t, q in zip(keys, trackers, qs, strict=True):
            if k not in drawn:
                drawn[k] = depth_maps([t], [q], self.rig)[0]
        self._drawn = drawn
        return [drawn[k] for k in keys]

    def views_seen(
        self, trackers: Sequence[Tracker], qs: Sequence[np.ndarray], unions: Mapping[str, np.ndarray]
    ):
        """(P,) int: per person at ``qs[p]``, the views in which at least ``keep_cover`` of its
        drawn pixels that no nearer body hides lie on foreground (and they are at least
        ``min_view_pixels``): a person drawn where the images show nobody has left."""
        o = self.options
        depths = self.depths(trackers, qs)
        hidden = hidden_masks(depths, 0)
        seen = np.zeros(len(trackers), int)
        for p in range(len(trackers)):
            for j, name in enumerate(self.rig.names):
                if name not in unions:
                    continue
                own = np.isfinite(depths[p][j]) & ~hidden[p][j]
                n = int(np.count_nonzero(own))
                if n >= o.min_view_pixels and np.count_nonzero(own & (unions[name] > 0)) >= o.keep_cover * n:
                    seen[p] += 1
        return seen

    def step(
        self,
        frame: int,
        trackers: Sequence[Tracker],
        images: Mapping[str, np.ndarray],
        unions: Mapping[str, np.ndarray],
        keypoints: Sequence[Mapping[str, Keypoints2D]] | None = None,
    ) -> tuple[list[FrameOutcome], list[dict[str, Evidence]], np.ndarray]:
        """Track every person of ``trackers`` through frame ``frame``.

        The masks are drawn from the predicted poses; with ``passes`` k > 1, each person
        overlapping another in a view is first fitted alone (``FrameSolver.fit`` from its
        prediction, no checks, its tracker's state untouched) and the masks drawn again from
        those fits, k - 1 times. Then each person's frame is tracked (``Tracker.step``), in
        ``ordered`` order, the masks redrawn after each fit of a person who overlaps another.

        Args:
            frame: the frame index.
            trackers: the people tracked in this frame.
            images: per camera the frame's image (a camera left out is a view without evidence).
            unions: per camera the (H, W) uint8 mask of everybody.
            keypoints: per person, camera name -> its detected 2-D keypoints there
                (``tracker.track.people_keypoints``), put in its evidence for the keypoint term.

        Returns:
            (outcomes, evidence, hidden) per person: the frame's outcome, the evidence of its
            fit per camera, and (P, J) its drawn pixels that the masks it was fitted with hid
            (another person in front), per camera.
        """
        o = self.options
        if not trackers:
            return [], [], np.zeros((0, len(self.rig)), int)
        self._keypoints = keypoints
        predicted = [t.predict() for t in trackers]
        qs = list(predicted)
        depths = self.depths(trackers, qs)
        hidden = hidden_masks(depths, o.grow_px)
        for _ in range(1, o.passes):
            involved = overlapping(depths, o.hidden_pixels)
            if not involved:
                break
            for p in involved:
                boxes = trackers[p].predicted_boxes(predicted[p])
                ev = self._evidence(p, images, unions, hidden, boxes)
                per_camera = [ev.get(name) for name in self.rig.names]
                if any(e is not None and not e.empty for e in per_camera):
                    qs[p] = self._quick(trackers[p]).fit(predicted[p], per_camera).q
            depths = self.depths(trackers, qs)
            hidden = hidden_masks(depths, o.grow_px)
        n = len(trackers)
        outcomes: list = [None] * n
        evidence: list = [None] * n
        used = [None] * n  # the masks each person was fitted with
        order = range(n)
        if o.ordered:  # the least hidden first; the others' masks then drawn from its fit
            counts = hidden_counts(depths, hidden).sum(axis=1)
            order = sorted(range(n), key=lambda p: (counts[p], p))
        for k, p in enumerate(order):
            if o.ordered and k > 0 and order[k - 1] in overlapping(depths, o.hidden_pixels):
                depths = self.depths(trackers, qs)
                hidden = hidden_masks(depths, o.grow_px)
            seen: dict[str, Evidence] = {}

            def evidence_fn(i, boxes, p=p, seen=seen, hidden=hidden):
                seen.update(self._evidence(p, images, unions, hidden, boxes))
                return seen

            outcomes[p] = trackers[p].step(frame, evidence_fn)
            evidence[p], used[p] = seen, (depths, hidden)
            qs[p] = outcomes[p].q
        counts = np.array([hidden_counts(*used[p])[p] for p in range(n)]).reshape(n, -1)
        return outcomes, evidence, counts

    def _quick(self, tracker: Tracker) -> FrameSolver:
        """The solver of the masks' quick fits: the tracker's, capped at ``quick_iter``."""
        key = id(tracker.solver)
        if key not in self._quick_solvers:
            so = tracker.solver.options
            self._quick_solvers = {**self._quick_solvers, key: FrameSolver(tracker.body, tracker.rig, replace(
                so, max_iter=min(so.max_iter, self.options.quick_iter)))}  # fmt: skip
        return self._quick_solvers[key]

    def _evidence(self, p, images, unions, hidden, boxes) -> dict[str, Evidence]:
        """Person p's evidence per camera (the frame loop's ``EvidenceFn`` contract: boxes
        None, the whole images; a camera whose box is None gets no evidence)."""
        out = {}
        for j, cam in enumerate(self.rig.cameras):
            name = cam.name
            if name not in images or name not in unions:
                continue
            box = None if boxes is None else boxes.get(name)
            if boxes is not None and box is None:  # nobody predicted in this view
                out[name] = Evidence.none(name, cam.size, Roi(0, 0, 0, 0), "no predicted body box")
                continue
            ev = person_evidence(images[name], unions[name], hidden[p][j], box, self.evidence, name)
            kp = self._keypoints[p].get(name) if self._keypoints is not None else None
            out[name] = ev if kp is None or ev.empty else replace(ev, keypoints=kp)
        return out
