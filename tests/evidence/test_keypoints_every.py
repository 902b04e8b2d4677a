"""The pose model on one frame in K per view, a light mask model between
(``SegmenterEvidence(keypoints_every=K, mask_model=...)``)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tracker.body.keypoint_names import DETECTOR_NAMES
from tracker.errors import OptionError
from tracker.evidence import segmenter
from tracker.evidence.mask_segmenter import has_keypoints
from tracker.evidence.roi import Roi
from tracker.evidence.segmented import SegmenterEvidence
from tracker.evidence.segmenter import PersonDetection, Segmenter

SIZE = (160, 120)
BOX = (60.0, 20.0, 100.0, 100.0)  # the person: an ellipse inside it
CAMERAS = ("a", "b", "c", "d")


def _image() -> np.ndarray:
    image = np.full((SIZE[1], SIZE[0], 3), 60, np.uint8)
    cv2.ellipse(image, (80, 60), (18, 38), 0, 0, 360, (200, 200, 200), -1)
    return image


def _person_mask(roi: Roi, image: np.ndarray, elsewhere: bool = False) -> np.ndarray:
    grey = cv2.cvtColor(roi.crop(image), cv2.COLOR_BGR2GRAY)
    mask = np.where(grey > 128, 255, 0).astype(np.uint8)
    if elsewhere:  # someone else: a blob in the crop's corner, off the predicted box
        mask[:] = 0
        mask[:12, :12] = 255
    return mask


class FakePose(Segmenter):
    """Mask and keypoints (inside the person's box); records the calls."""

    def __init__(self):
        self.calls = 0

    def detect(self, image, roi=None):
        self.calls += 1
        roi = roi or Roi.full((image.shape[1], image.shape[0]))
        k = len(DETECTOR_NAMES)
        rng = np.random.default_rng(self.calls)
        keypoints = np.column_stack([rng.uniform(65, 95, k), rng.uniform(25, 95, k)])
        return PersonDetection(roi, _person_mask(roi, image), keypoints, np.full(k, 0.9))


class FakeMask(Segmenter):
    """A mask alone: the person's, or ``elsewhere`` someone else's."""

    def __init__(self, elsewhere: bool = False):
        self.calls, self.elsewhere = 0, elsewhere

    def detect(self, image, roi=None):
        self.calls += 1
        roi = roi or Roi.full((image.shape[1], image.shape[0]))
        k = len(DETECTOR_NAMES)
        return PersonDetection(
            roi, _person_mask(roi, image, self.elsewhere), np.full((k, 2), np.nan), np.zeros(k)
        )


def _frames(ev: SegmenterEvidence, indices) -> list[dict]:
    image = _image()
    return [ev.frame({c: image for c in CAMERAS}, {c: BOX for c in CAMERAS}, index=i) for i in indices]


def test_each_view_runs_the_pose_model_on_one_frame_in_k_staggered():
    pose, light = FakePose(), FakeMask()
    ev = SegmenterEvidence(pose, mask_model=light, keypoints_every=2)
    frames = _frames(ev, range(1, 5))
    for i, evidence in zip(range(1, 5), frames, strict=True):
        with_keypoints = [c for c in CAMERAS if evidence[c].keypoints is not None]
        # camera k (the first frame's order) has the pose model at the frames with (i + k) % 2 == 0
        assert with_keypoints == [c for k, c in enumerate(CAMERAS) if (i + k) % 2 == 0]
        assert all(not evidence[c].empty for c in CAMERAS)  # the light mask is evidence too
    assert pose.calls == 8 and light.calls == 8  # half of the 16 views each


def test_a_light_mask_that_fails_the_subject_check_falls_back_to_the_pose_model():
    pose, light = FakePose(), FakeMask(elsewhere=True)
    ev = SegmenterEvidence(pose, mask_model=light, keypoints_every=4)
    (evidence,) = _frames(ev, [1])
    assert light.calls == 3 and pose.calls == 4  # three light attempts, all three redone
    assert all(evidence[c].keypoints is not None for c in CAMERAS)


def test_without_an_index_or_with_k_1_the_pose_model_does_every_view():
    for every, index in ((4, None), (1, 3)):
        pose, light = FakePose(), FakeMask()
        ev = SegmenterEvidence(pose, mask_model=light, keypoints_every=every)
        _frames(ev, [index])
        assert (pose.calls, light.calls) == (4, 0)


def test_keypoints_every_must_be_a_whole_number():
    for bad in (0, 1.5, -2):
        with pytest.raises(OptionError, match="keypoints_every"):
            SegmenterEvidence(FakePose(), keypoints_every=bad)
    from tracker.pipeline.options import RunOptions

    with pytest.raises(OptionError, match="keypoints_every"):
        RunOptions(keypoints_every=0)


@pytest.mark.skipif(not segmenter.available(), reason='needs the segmenter: pip install -e ".[video]"')
def test_the_light_mask_model_outlines_a_rendered_person_as_well_as_the_pose_model(tmp_path):
    """On a render with its true masks: the light model's mask overlaps the truth as the pose
    model's does. Measured on 4 views of the walk (IoU 0.81-0.93 light, 0.81-0.95 pose); the
    bound, 0.75, leaves room for the cone body, which is no person the models were trained on."""
    from importlib import resources

    from tracker.body import Body
    from tracker.camera.rig import Rig
    from tracker.evidence.mask_segmenter import GENERAL, LANDSCAPE, MediaPipeMaskSegmenter
    from tracker.ik import fit_sequence
    from tracker.io.take import open_take
    from tracker.io.trc import read_trc
    from tracker.synth.scene import SynthOptions
    from tracker.synth.writer import write_synthetic_take

    trc = read_trc(str(resources.files("tracker").joinpath("data", "walk.trc"))).first(1)
    body, qs, _ = fit_sequence(Body.from_urdf(), trc, restart=None)
    write_synthetic_take(
        tmp_path, body, qs, Rig.ring(4, (640, 480)), rate=30, options=SynthOptions(clutter=10)
    )
    with open_take(tmp_path) as opened:
        images, masks = opened.frames.read(0), opened.frames.read_masks(0)
    roi = Roi(210, 60, 450, 460)  # the person, with room around
    for model in (GENERAL, LANDSCAPE):
        light = MediaPipeMaskSegmenter(model)
        try:
            for name, image in images.items():
                det = light.detect(image, roi)
                assert det is not None and not has_keypoints(det)
                truth, got = masks[name][roi.slices] > 0, det.mask > 0
                assert (truth & got).sum() / (truth | got).sum() > 0.75, (model, name)
        finally:
            light.close()
