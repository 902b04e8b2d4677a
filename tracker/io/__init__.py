"""Data files (layer L2): takes, frames, result folders, TRC, joint-angle CSV, detections and
exports (OpenSim, BVH, C3D, .mot).

- ``take``: ``open_take``, the one reader of a take folder; ``frames``: its images and videos;
  ``rate``: its frame rate.
- ``results``: a result folder (written frame by frame, resumable), ``FrameRecord`` and the flag
  sets; ``qcsv``: q.csv; ``trc``: TRC in and out; ``detections``: keypoints2d.csv.
- ``export``: ``tracker export``; ``osim``, ``mot``, ``bvh``, ``bvh_parts``, ``c3d``, ``markers``
  and ``axes`` (the one Y-up convention) behind it.

Calibration files are the cameras' own (``tracker.camera``), URDF the body's (``tracker.body``).

May import: L0-L1 (``errors``, ``util``, ``body``, ``camera``).
"""
