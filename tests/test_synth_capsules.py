"""The round-cone renderer: a silhouette close to the cones' but not theirs."""

import numpy as np

from tracker.body import Body
from tracker.camera import Rig
from tracker.synth.capsules import capsule_mask, write_capsule_take
from tracker.synth.render import render


def test_capsule_silhouette_overlaps_the_cones_without_matching_them():
    body = Body.from_urdf()
    cam = Rig.ring(2, (320, 240)).cameras[0]
    q = body.neutral()
    caps = capsule_mask(body, q, cam) > 0
    cones = render(body, q, cam).mask > 0
    iou = np.count_nonzero(caps & cones) / np.count_nonzero(caps | cones)
    assert 0.6 < iou < 0.97  # the same person, other shapes (round sections, rounded ends)


def test_capsule_take_has_images_masks_and_truth(tmp_path):
    body = Body.from_urdf()
    write_capsule_take(tmp_path / "t", body, body.neutral()[None], Rig.ring(2, (160, 120)), rate=30)
    for sub in ("images/cam0/000000.png", "masks/cam0/000000.png", "truth.trc", "take.json"):
        assert (tmp_path / "t" / sub).is_file()
