"""The frame loop (layer L5): predict, build evidence, fit, check, recover, record; and the
start pose.

- ``tracker``: ``Tracker``, the frame loop.
- ``options``: ``TrackerOptions``.
- ``record``: ``FrameOutcome`` and ``summarise`` (a run's totals).
- ``checks``: the divergence and mismatch checks of a fitted frame.
- ``segmenter_loop``: the segmenter's evidence and keypoints inside the frame loop.
- ``autostart``: the automatic first pose from the first frames' keypoints.
- ``landmarks``: the model's keypoints against the detector's.

May import: L0-L4.
"""

from tracker.track.options import TrackerOptions
from tracker.track.record import FrameOutcome, summarise
from tracker.track.tracker import Tracker

__all__ = ["FrameOutcome", "Tracker", "TrackerOptions", "summarise"]
