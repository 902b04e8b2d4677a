"""OpenCV's own thread pool under the evidence builder's parallel workers (tracker.util.threads)."""

from __future__ import annotations

import gc

import cv2
import numpy as np
import pytest

from tracker.evidence.background import GaussianBackground
from tracker.evidence.builder import EvidenceBuilder
from tracker.util import threads
from tracker.util.threads import OpenCVOneThread


@pytest.fixture
def opencv_threads():
    """OpenCV at 3 threads for the test (so that "one thread" is visible on any machine), with
    no hold alive before; afterwards OpenCV's count and the holds are as they were, even when
    the test failed half-way."""
    before, holders = cv2.getNumThreads(), threads._opencv_holders
    assert holders == 0, "a hold from an earlier test is still alive"
    cv2.setNumThreads(3)
    yield 3
    threads._opencv_holders = holders
    cv2.setNumThreads(before)


def test_a_parallel_builder_holds_opencv_at_one_thread_until_closed(opencv_threads):
    serial = EvidenceBuilder(workers=1)
    assert cv2.getNumThreads() == opencv_threads  # one worker: OpenCV keeps its pool
    a = EvidenceBuilder(workers=2)
    assert cv2.getNumThreads() == 1
    b = EvidenceBuilder(workers=2)
    a.close()
    assert cv2.getNumThreads() == 1  # b still runs its workers
    a.close()  # closing twice gives nothing back twice
    assert cv2.getNumThreads() == 1
    b.close()
    assert cv2.getNumThreads() == opencv_threads
    serial.close()


def test_a_builder_dropped_without_close_gives_opencv_back(opencv_threads):
    builder = EvidenceBuilder(workers=2)
    assert cv2.getNumThreads() == 1
    del builder
    gc.collect()
    assert cv2.getNumThreads() == opencv_threads


def test_the_hold_is_idempotent(opencv_threads):
    hold = OpenCVOneThread()
    hold.release()
    hold.release()  # counted once: the next hold is again the first one
    assert cv2.getNumThreads() == opencv_threads
    again = OpenCVOneThread()
    assert cv2.getNumThreads() == 1
    again.release()
    assert cv2.getNumThreads() == opencv_threads


def test_the_evidence_does_not_depend_on_opencv_threads(opencv_threads):
    """The same maps to the bit with the builder's workers (OpenCV on one thread) and in turn
    with OpenCV's pool (3 threads): a person-like blob on a textured VGA background,
    background subtraction, one region around it and one whole image."""
    rng = np.random.default_rng(3)
    background = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    frames = [np.clip(background.astype(int) + rng.normal(0, 3, background.shape), 0, 255).astype(np.uint8)
              for _ in range(5)]  # fmt: skip
    image = frames[0].copy()
    cv2.ellipse(image, (320, 240), (70, 160), 10, 0, 360, (40, 200, 90), -1)
    cv2.line(image, (280, 160), (370, 320), (200, 30, 30), 6)
    model = GaussianBackground.from_frames(frames)
    boxes = {"a": (220.0, 60.0, 420.0, 420.0), "b": None}
    images = {"a": image, "b": image}
    with EvidenceBuilder({"a": model, "b": model}, workers=1) as one:
        ref = one.frame(images, boxes)
    with EvidenceBuilder({"a": model, "b": model}, workers=2) as two:
        assert cv2.getNumThreads() == 1
        par = two.frame(images, boxes)
    for name in images:
        assert not ref[name].empty
        assert np.array_equal(ref[name].distance.view(np.uint32), par[name].distance.view(np.uint32))
        assert np.array_equal(ref[name].silhouette, par[name].silhouette)
