"""The frames read ahead (``tracker.io.prefetch.FramePrefetcher``): the same frames, masks and
problems as a plain read, from PNG folders and videos, with at most ``depth`` frames ahead."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tests.io.test_evidence_frames import HEIGHT, N_FRAMES, SIZES, WIDTH, marker_frame, marker_index, take  # noqa: F401
from tracker.io.frames import TakeFrames
from tracker.io.prefetch import FramePrefetcher


def _same(a, b) -> None:
    images_a, masks_a, problems_a = a
    frame_b = b
    assert images_a.keys() == frame_b.images.keys() and problems_a == frame_b.problems
    for name, image in images_a.items():
        assert (image is None) == (frame_b.images[name] is None)
        if image is not None:
            assert np.array_equal(image, frame_b.images[name])
    assert (masks_a is None) == (frame_b.masks is None)
    if masks_a is not None:
        assert masks_a.keys() == frame_b.masks.keys()
        for name, mask in masks_a.items():
            assert np.array_equal(mask, frame_b.masks[name])


@pytest.mark.parametrize("depth", [1, 3])
def test_prefetched_frames_are_the_frames_read_in_order(take, depth):  # noqa: F811
    frames = TakeFrames(take, SIZES)
    reader = FramePrefetcher(frames, use_masks=True, depth=depth)
    try:
        for i in range(N_FRAMES):
            got = reader.get(i, next_index=i + 1)
            _same(got, frames.read_available(i, masks=True))
            assert got[1].keys() == {"left"}  # only the camera with masks has one
            # never more than `depth` frames read ahead, never past the take's end
            assert len(reader._pending) <= depth
            assert all(i < j < N_FRAMES for j in reader._pending)
        _same(reader.peek(2), frames.read_available(2, masks=True))  # a frame already returned
    finally:
        reader.close()


def test_without_masks_none_are_returned(take):  # noqa: F811
    frames = TakeFrames(take, SIZES)
    reader = FramePrefetcher(frames, use_masks=False)
    try:
        images, masks, problems = reader.get(0, next_index=1)
        assert masks is None and problems == {} and set(images) == {"left", "right"}
    finally:
        reader.close()


def test_a_dropped_frame_is_a_problem_of_its_camera_only(take):  # noqa: F811
    (take / "images" / "right" / "000003.png").unlink()
    frames = TakeFrames(take, SIZES)
    reader = FramePrefetcher(frames, use_masks=True, depth=2)
    try:
        for i in range(N_FRAMES):
            images, _, problems = reader.get(i, next_index=i + 1)
            if i == 3:
                assert images["right"] is None and "frame 3 is missing" in problems["right"]
                assert marker_index(images["left"]) == 3
            else:
                assert problems == {} and marker_index(images["right"]) == i
    finally:
        reader.close()


@pytest.mark.parametrize("threads", [None, 2])
def test_videos_are_read_in_step_by_their_own_threads(tmp_path, threads):
    """Each camera's video is read in frame order by its camera's thread (its own, or one it
    shares with another camera), whatever the order of ``get`` and ``peek`` (a look-ahead thread
    peeks at the next frame)."""
    rng = np.random.default_rng(1)
    (tmp_path / "videos").mkdir()
    names = ("a", "b", "c")
    for k, name in enumerate(names):
        writer = cv2.VideoWriter(
            str(tmp_path / "videos" / f"{name}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 25, (WIDTH, HEIGHT)
        )
        for i in range(N_FRAMES):
            writer.write(marker_frame(rng, i, k))
        writer.release()
    frames = TakeFrames(tmp_path, {n: (WIDTH, HEIGHT) for n in names})
    reader = FramePrefetcher(frames, use_masks=False, depth=2, stop=N_FRAMES, threads=threads)
    try:
        for i in range(N_FRAMES):
            if i + 1 < N_FRAMES:
                peeked = reader.peek(i + 1)[0]
                assert {marker_index(im) for im in peeked.values()} == {i + 1}
            images = reader.get(i, next_index=i + 1)[0]
            assert [marker_index(images[n]) for n in names] == [i] * len(names)
        assert not reader._pending  # stop: nothing read past the run's last frame
    finally:
        reader.close()
        frames.close()
