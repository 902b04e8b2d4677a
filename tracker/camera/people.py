"""Every person seen by the rig, numbered: the detections of all views associated across views
by triangulation consistency (``triangulate_person``, one person at a time).

The person nearest where the cameras aim (or ``near``) is found first, as the single-person
start finds the subject; the views' detections it used are then taken out, and the next person
is triangulated from what is left, until no two views agree on anyone. A person is one whom at
least ``min_views`` views agree on (two, at least): a detection that no other view confirms
is nobody (a reflection, a poster, a person outside the other views).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from tracker.camera.rig import Rig
from tracker.camera.triangulation import Candidate, TriangulatedPerson, triangulate_person
from tracker.errors import OptionError, TrackingError


@dataclass(frozen=True)
class Person:
    """One person of ``triangulate_people``.

    Attributes:
        number: 0 for the first found (the nearest the aim point), then 1, 2, ...
        triangulated: the person's keypoints and views; ``triangulated.views`` maps each
            camera to (index in that view's original candidate list, swapped).
    """

    number: int
    triangulated: TriangulatedPerson

    @property
    def cameras(self) -> tuple[str, ...]:
        """The views that agree on this person."""
        return tuple(self.triangulated.views)


def triangulate_people(
    rig: Rig,
    candidates: Mapping[str, Sequence[Candidate]],
    max_people: int = 4,
    min_views: int = 2,
    near: np.ndarray | None = None,
    **options,
) -> list[Person]:
    """The people seen by at least ``min_views`` views, numbered in the order found.

    Args:
        rig: the cameras.
        candidates: camera name -> the people detected in that view (``Segmenter.detect_people``).
        max_people: stop after this many.
        min_views: a person needs this many agreeing views (>= 2).
        near: (3,) metres: the first person is the one nearest this point (else the aim point).
        **options: passed to ``triangulate_person`` (``max_error``, ``min_confidence``, ``up``).

    Returns:
        The people; empty when no two views agree on anyone.
    """
    if int(min_views) != min_views or min_views < 2:
        raise OptionError("triangulate_people.min_views", "a whole number >= 2", min_views)
    if int(max_people) != max_people or max_people < 1:
        raise OptionError("triangulate_people.max_people", "a whole number >= 1", max_people)
    left = {name: list(enumerate(cands)) for name, cands in candidates.items()}
    people: list[Person] = []
    while len(people) < max_people:
        pool = {name: [c for _, c in items] for name, items in left.items() if items}
        if sum(1 for c in pool.values() if c) < min_views:
            break
        try:
            found = triangulate_person(rig, pool, near=near if not people else None, **options)
        except TrackingError:
            break
        if len(found.views) < min_views:
            break
        # each view's index back into its original list, and the detections used taken out
        views = {name: (left[name][k][0], swapped) for name, (k, swapped) in found.views.items()}
        for name, (k, _) in found.views.items():
            del left[name][k]
        people.append(Person(len(people), replace(found, views=views)))
    return people
