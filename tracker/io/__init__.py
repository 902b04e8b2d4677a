"""Data files (layer L2): takes, frames, result folders, TRC, joint-angle CSV, detections and
exports (OpenSim, BVH, C3D, .mot).

- ``take``: ``open_take``, the one reader of a take folder; ``take_calibration``: which
  calibration file it uses and which of its cameras; ``frames``: its cameras' frames read in
  step; ``sources``: one camera's image folder or video; ``rate``: its frame rate.
- ``results``: a result folder (written frame by frame, resumable), ``FrameRecord`` and the flag
  sets; ``result_folder``: the run that holds it (its lock), the files the tracker owns in it
  (``--force``), the checks before ``--resume``; ``qcsv``: q.csv; ``trc``: TRC in and out;
  ``detections``: keypoints2d.csv.
- ``export``: ``tracker export``; ``osim``, ``mot``, ``bvh`` (the motion), ``bvh_skeleton`` (its
  hierarchy), ``bvh_parts``, ``c3d``, ``markers`` and ``axes`` (the one Y-up convention) behind it.

Calibration files are the cameras' own (``tracker.camera``), URDF the body's (``tracker.body``).

May import: L0-L1 (``errors``, ``util``, ``body``, ``camera``).
"""
