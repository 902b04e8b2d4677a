"""A calibrated rig in meshcat (``tracker cameras extrinsics --html``): the cameras' viewing
pyramids and names (``viz.viewer.Viewer``), the board placements the calibration adjusted as
outlines, and, in a floor-board world (Z up), the shipped body standing at the origin for scale.

    save_rig_html(rig, board_outlines, "rig.html", up_is_z=True)
"""

from __future__ import annotations

import os
from pathlib import Path

import meshcat.geometry as mg
import numpy as np

from tracker.body import Body
from tracker.camera.rig import Rig
from viz.viewer import ROOT, Viewer

BOARD_COLOUR = 0x8A8A8A


def save_rig_html(rig: Rig, board_outlines, path: str | os.PathLike, up_is_z: bool = True) -> Path:
    """Write one self-contained meshcat page of ``rig`` and its boards.

    Args:
        rig: the calibrated cameras.
        board_outlines: (P, 4, 3) the corners of each board placement's printed area, world, metres.
        path: the HTML file to write.
        up_is_z: the world's Z is up (a floor-board world): the body is shown; otherwise hidden.
    """
    with Viewer(Body.from_urdf(None), rig) as viewer:
        for k, outline in enumerate(np.asarray(board_outlines, float).reshape(-1, 4, 3)):
            seg = np.stack([outline, np.roll(outline, -1, axis=0)], axis=1).reshape(-1, 3)
            viewer.vis[f"{ROOT}/boards/{k}"].set_object(
                mg.LineSegments(
                    mg.PointsGeometry(seg.T.astype(np.float32)), mg.LineBasicMaterial(color=BOARD_COLOUR)
                )
            )
        if not up_is_z:
            viewer.vis[f"{ROOT}/body"].set_property("visible", False)
        return viewer.save_html(path)
