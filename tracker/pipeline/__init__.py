"""Whole takes (layer L7): track or calibrate a take folder, long takes in chunks, many takes
on Dask, evaluation against the truth.

- ``track_take``: ``tracker track`` (a take folder -> a result folder, resumable).
- ``options``: its settings.
- ``calibrate_take``: ``tracker calibrate`` (the subject's shape from a take).
- ``chunks``: a long take in chunks, stitched.
- ``batch``: many takes on Dask; ``worker``: one take as a Dask job.
- ``sessions``: the take folders under a session folder.
- ``evaluation``: MPJPE and joint-angle errors against a truth TRC.
- ``camera_calibration``: ``tracker cameras intrinsics|extrinsics`` (a folder of board images
  or videos per camera -> TOML and report), with ``camera_views`` (the frames, the boards
  found) and ``rig_picture`` (the rig as a PNG).

May import: L0-L6.
"""
