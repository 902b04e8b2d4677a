"""Track a synthetic take with the library API (what `tracker demo` does, step by step).

Shows: synthesising a take from a motion clip, tracking it frame by frame with the Tracker,
and measuring the error against the rendered truth. Run:

    python examples/track_synthetic.py [--frames 10] [--out /tmp/example]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from tracker.body import Body
from tracker.evidence.builder import EvidenceBuilder
from tracker.ik import initial_pose_from_trc
from tracker.io.take import open_take
from tracker.io.trc import read_trc
from tracker.synth.clip import shipped_clip, synthesise_take
from tracker.track.tracker import Tracker


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=10)
    parser.add_argument("--out", default="/tmp/tracker_example")
    args = parser.parse_args()
    take = Path(args.out) / "take"

    # 1. a 6-camera 640x480 take of the shipped walk (IK retargeting, ray-cast rendering, noise)
    synthesise_take(shipped_clip("walk"), take, cameras=6, size=(640, 480), frames=args.frames)
    opened = open_take(take)
    rig, frames = opened.rig, opened.frames

    # 2. the body scaled to the subject and its first pose, by IK on the first TRC frame
    body, q0 = initial_pose_from_trc(Body.from_urdf(), take / "truth.trc")

    # 3. evidence by background subtraction (the take's empty-scene frames), then the frame loop
    builder = EvidenceBuilder.from_take(frames, use_masks=False)
    tracker = Tracker(body, rig, q0)
    truth = read_trc(take / "truth.trc").points
    evidence_fn = builder.evidence_fn(frames)  # reads frame i, builds its evidence around the boxes
    for i in range(len(frames)):
        outcome = tracker.step(i, evidence_fn)
        error_mm = 1e3 * np.linalg.norm(outcome.keypoints - truth[i], axis=1).mean()
        fit = outcome.fit
        fitted = f"{fit.iterations} iterations, RMS {fit.rms_px:.2f} px" if fit else "no fit (coasting)"
        print(f"frame {i:3d}: {fitted}, MPJPE {error_mm:.1f} mm {' '.join(outcome.flags)}")


if __name__ == "__main__":
    main()
