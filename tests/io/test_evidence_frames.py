"""Reading a take's cameras in step (image folders, videos, masks, empty-scene frames), bad takes."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tracker.errors import EvidenceError, FrameCountMismatch, ImageReadError, ImageSizeMismatch
from tracker.evidence import EvidenceBuilder, GaussianBackground
from tracker.io.frames import TakeFrames
from tracker.io.sources import read_image

WIDTH, HEIGHT = 160, 120
N_FRAMES = 5


def marker_frame(rng, index: int, camera: int) -> np.ndarray:
    """Grey noise with a bright 12 px square whose column encodes the frame index."""
    image = rng.integers(40, 80, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    x = 10 + 25 * index
    image[40 + 10 * camera : 52 + 10 * camera, x : x + 12] = 250
    return image


def marker_index(image: np.ndarray) -> int:
    """The frame index read back from the square (robust to lossy video compression)."""
    columns = image.mean(axis=(0, 2))
    return int(round((np.argmax(np.convolve(columns, np.ones(12), "valid")) - 10) / 25))


def person_mask(index: int) -> np.ndarray:
    mask = np.zeros((HEIGHT, WIDTH), np.uint8)
    cv2.ellipse(mask, (50 + 10 * index, 60), (18, 30), 0, 0, 360, 255, -1)
    return mask


def write_images(folder: Path, frames) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for i, frame in enumerate(frames):
        assert cv2.imwrite(str(folder / f"{i:06d}.png"), frame)


@pytest.fixture
def take(tmp_path):
    """Two cameras as image folders, masks for "left", empty-scene frames for "right"."""
    rng = np.random.default_rng(0)
    for k, name in enumerate(["left", "right"]):
        write_images(tmp_path / "images" / name, [marker_frame(rng, i, k) for i in range(N_FRAMES)])
    write_images(tmp_path / "masks" / "left", [person_mask(i) for i in range(N_FRAMES)])
    empty = [rng.integers(40, 80, (HEIGHT, WIDTH, 3), dtype=np.uint8) for _ in range(3)]
    write_images(tmp_path / "background" / "right", empty)
    return tmp_path


SIZES = {"right": (WIDTH, HEIGHT), "left": (WIDTH, HEIGHT)}


def test_take_reads_every_camera_in_step_in_calibration_order(take):
    frames = TakeFrames(take, SIZES)
    assert len(frames) == N_FRAMES and frames.cameras == ("right", "left")
    for i in (3, 0, 4):  # random access
        images = frames.read(i)
        assert list(images) == ["right", "left"]
        assert all(marker_index(image) == i for image in images.values())
        assert images["left"].shape == (HEIGHT, WIDTH, 3) and images["left"].dtype == np.uint8
    assert [marker_index(images["left"]) for images in frames] == list(range(N_FRAMES))


def test_take_reads_masks_and_empty_scene_frames(take):
    frames = TakeFrames(take, SIZES)
    assert frames.has_masks("left") and not frames.has_masks("right")
    masks = frames.read_masks(2)
    assert list(masks) == ["left"]
    np.testing.assert_array_equal(masks["left"], person_mask(2))
    assert len(frames.background_frames("right")) == 3
    assert frames.background_frames("left") == []


def test_take_reads_videos_in_step(tmp_path):
    rng = np.random.default_rng(1)
    (tmp_path / "videos").mkdir()
    for k, (name, fourcc, ext) in enumerate([("a", "mp4v", ".mp4"), ("b", "MJPG", ".avi")]):
        writer = cv2.VideoWriter(
            str(tmp_path / "videos" / f"{name}{ext}"), cv2.VideoWriter_fourcc(*fourcc), 25, (WIDTH, HEIGHT)
        )
        assert writer.isOpened()
        for i in range(N_FRAMES):
            writer.write(marker_frame(rng, i, k))
        writer.release()
    with TakeFrames(tmp_path, {"a": (WIDTH, HEIGHT), "b": (WIDTH, HEIGHT)}) as frames:
        assert len(frames) == N_FRAMES
        assert [marker_index(images["a"]) for images in frames] == list(range(N_FRAMES))
        assert {marker_index(image) for image in frames.read(1).values()} == {1}  # a seek back


def test_a_camera_with_fewer_frames_is_a_missing_view_for_those_it_lacks(take):
    """As a frame dropped mid-take is (issue 27): the take is as long as its longest camera."""
    (take / "images" / "right" / f"{N_FRAMES - 1:06d}.png").unlink()
    with pytest.warns(UserWarning, match=r"camera 'right' has 4 of the take's 5 frames.*dropped:right"):
        frames = TakeFrames(take, SIZES)
    assert len(frames) == N_FRAMES and frames.frame_counts == {"right": 4, "left": 5}
    got = frames.read_available(N_FRAMES - 1)
    assert got.images["right"] is None and marker_index(got.images["left"]) == N_FRAMES - 1
    assert "frame 4 is missing: camera 'right' has 4 frames, the take 5" in got.problems["right"]
    with pytest.raises(ImageReadError, match="camera 'right' has 4 frames"):
        frames.read(N_FRAMES - 1)


def test_a_mask_count_that_differs_from_the_frames_raises(take):
    (take / "masks" / "left" / "000000.png").unlink()
    with pytest.raises(FrameCountMismatch, match="left masks"):
        TakeFrames(take, SIZES)


def test_an_image_size_other_than_the_calibration_raises_naming_camera_and_file(take):
    with pytest.raises(ImageSizeMismatch, match=r"camera 'left': .*000000\.png is 160x120.*200x120") as info:
        TakeFrames(take, {"right": (WIDTH, HEIGHT), "left": (200, HEIGHT)})
    assert info.value.camera == "left" and info.value.expected == (200, HEIGHT)


def test_a_later_frame_of_another_size_raises_when_read(take):
    cv2.imwrite(str(take / "images" / "right" / "000003.png"), np.zeros((HEIGHT, WIDTH + 2, 3), np.uint8))
    frames = TakeFrames(take, SIZES)
    frames.read(2)
    with pytest.raises(ImageSizeMismatch, match=r"'right'.*000003\.png is 162x120"):
        frames.read(3)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty"])
def test_a_corrupt_png_raises_naming_the_file(take, damage):
    path = take / "images" / "left" / "000002.png"
    data = path.read_bytes()
    path.write_bytes(
        {"garbage": b"\x89PNG not really", "truncated": data[: len(data) // 2], "empty": b""}[damage]
    )
    frames = TakeFrames(take, SIZES)
    with pytest.raises(ImageReadError, match=r"left[/\\]000002\.png: not a decodable image") as info:
        frames.read(2)
    assert info.value.path == str(path)


def test_a_missing_image_file_raises_naming_it(tmp_path):
    with pytest.raises(ImageReadError, match="nothere.png"):
        read_image(tmp_path / "nothere.png")


def test_a_camera_without_images_or_video_raises_naming_it(take):
    with pytest.raises(EvidenceError, match="camera 'centre': neither"):
        TakeFrames(take, {**SIZES, "centre": (WIDTH, HEIGHT)})


def test_a_frame_index_out_of_range_raises(take):
    frames = TakeFrames(take, SIZES)
    with pytest.raises(EvidenceError, match="frame 5 is out of range.*5 frames"):
        frames.read(N_FRAMES)


def test_builder_from_take_uses_masks_empty_scene_frames_or_the_temporal_median(take):
    frames = TakeFrames(take, SIZES)
    builder = EvidenceBuilder.from_take(frames)
    assert set(builder.backgrounds) == {"right"}  # "left" has masks
    evidence = builder.take_frame(frames, 1, bboxes={"left": (20, 20, 100, 100)})
    assert list(evidence) == ["right", "left"]
    np.testing.assert_array_equal(evidence["left"].full("silhouette"), person_mask(1))
    assert not evidence["right"].empty  # the bright square is foreground
    # Without empty-scene frames the background comes from the take itself.
    for path in (take / "background" / "right").iterdir():
        path.unlink()
    builder = EvidenceBuilder.from_take(TakeFrames(take, SIZES))
    assert isinstance(builder.backgrounds["right"], GaussianBackground)
