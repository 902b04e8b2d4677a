"""The 2-D keypoint detector's names, in the order every detection is stored, and the
permutation that exchanges left and right (a view from behind often swaps them)."""

from __future__ import annotations

import numpy as np

#: Keypoints a detector gives, in this order (Pose2Sim-style names; "Nose" is extra).
DETECTOR_NAMES = (
    "Nose", "Head", "RShoulder", "LShoulder", "RElbow", "LElbow", "RWrist", "LWrist",
    "RHip", "LHip", "RKnee", "LKnee", "RAnkle", "LAnkle", "RBigToe", "LBigToe",
)  # fmt: skip
#: Index permutation of DETECTOR_NAMES that swaps left and right.
SWAP = np.array(
    [DETECTOR_NAMES.index(n.replace("R", "#", 1).replace("L", "R", 1).replace("#", "L", 1))
     if n[0] in "RL" and n[1].isupper() else i for i, n in enumerate(DETECTOR_NAMES)]
)  # fmt: skip
