"""The round-cone renderer: a silhouette close to the cones' but not theirs."""

import numpy as np

from tracker.body import Body
from tracker.camera.rig import Rig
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


def test_capsule_take_without_masks_has_an_empty_scene_and_no_masks(tmp_path):
    body = Body.from_urdf()
    rig = Rig.ring(2, (160, 120))
    write_capsule_take(tmp_path / "t", body, body.neutral()[None], rig, rate=30, masks=False)
    assert not (tmp_path / "t" / "masks").exists()
    assert any((tmp_path / "t" / "background" / "cam0").iterdir())
    assert (tmp_path / "t" / "images" / "cam0" / "000000.png").is_file()


def test_irregular_rig_has_five_uneven_distorted_cameras_that_see_the_subject():
    """Five cameras, each with distortion, at uneven azimuth gaps (not a ring: the gaps differ
    by more than 30 degrees) and heights; a standing body's keypoints project inside every
    image, 10 px from its border."""
    from tracker.synth.rigs import irregular_rig

    rig = irregular_rig((320, 240), np.random.default_rng(0))
    assert len(rig.cameras) == 5
    assert all(cam.has_distortion for cam in rig.cameras)
    centres = np.array([cam.center for cam in rig.cameras])
    azimuths = np.sort(np.degrees(np.arctan2(centres[:, 1], centres[:, 0])) % 360)
    gaps = np.diff(np.append(azimuths, azimuths[0] + 360))
    assert gaps.max() - gaps.min() > 30
    assert np.ptp(centres[:, 2]) > 0.3
    body = Body.from_urdf()
    points = body.keypoints(body.neutral())
    for cam in rig.cameras:
        p = cam.project(points)
        assert np.all(p >= 10) and np.all(p <= np.array(cam.size) - 10), cam.name
