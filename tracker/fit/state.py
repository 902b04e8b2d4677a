"""The frame's cost at one configuration: every term's state, and their sum."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracker.contours.records import Contours
from tracker.fit.keypoint_term import KeypointState
from tracker.fit.silhouette_term import SilhouetteState


@dataclass(frozen=True)
class FrameState:
    """The cost and its terms' states at one configuration.

    Attributes:
        q: (nq,) the configuration.
        terms: each term's state, in the solver's order (chamfer, prior, then keypoints when
            the frame has labelled detections).
        cost: the frame's cost, the terms' costs summed in that order, pixels^2.
    """

    q: np.ndarray
    terms: tuple
    cost: float

    @property
    def contours(self) -> Contours:
        """The predicted contours (the chamfer term's)."""
        return self.terms[0].contours

    @property
    def used(self) -> np.ndarray:
        """(M,) bool: contour points visible and on a chamfer map."""
        return self.terms[0].used

    @property
    def r(self) -> np.ndarray:
        """(U,) chamfer values at the used points, pixels."""
        return self.terms[0].r

    @property
    def grad(self) -> np.ndarray:
        """(U, 2) chamfer gradients at the used points."""
        return self.terms[0].grad

    @property
    def weights(self) -> np.ndarray:
        """(U,) IRLS weights at the used points."""
        return self.terms[0].weights

    @property
    def data_cost(self) -> float:
        """The chamfer term's cost, pixels^2."""
        return self.terms[0].cost

    @property
    def keypoints(self) -> KeypointState | None:
        """The keypoint term's state, or None when the frame has no labelled detections."""
        return next((t for t in self.terms if isinstance(t, KeypointState)), None)

    @property
    def silhouette(self) -> SilhouetteState | None:
        """The image->model silhouette term's state, or None when it is off."""
        return next((t for t in self.terms if isinstance(t, SilhouetteState)), None)
