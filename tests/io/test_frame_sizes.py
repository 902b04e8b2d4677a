"""Frames up to 16 px smaller than the calibrated size (codec padding) are padded at the
right/bottom with one warning per camera; any other size is refused (ImageSizeMismatch)."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from tracker.errors import ImageSizeMismatch
from tracker.io.frames import MAX_SIZE_PADDING, TakeFrames
from tracker.io.sources import list_images
from tracker.io.trc import read_trc
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import track_take
from tracker.synth.clip import shipped_clip, synthesise_take

CALIBRATED = (80, 60)  # width, height
N_FRAMES = 3


def frame(rng, size) -> np.ndarray:
    return rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)


def write_folder(take: Path, name: str, size, rng, kind: str = "images") -> list[np.ndarray]:
    folder = take / kind / name
    folder.mkdir(parents=True)
    frames = [frame(rng, size) for _ in range(N_FRAMES)]
    for i, f in enumerate(frames):
        assert cv2.imwrite(str(folder / f"{i:06d}.png"), f if kind == "images" else f[..., 0])
    return frames


def write_video(take: Path, name: str, size) -> None:
    """A lossless-enough MJPG .avi of ``size``; checks the codec kept that size (some round it)."""
    (take / "videos").mkdir(exist_ok=True)
    path = take / "videos" / f"{name}.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, size)
    assert writer.isOpened()
    for i in range(N_FRAMES):
        writer.write(np.full((size[1], size[0], 3), 40 * (i + 1), np.uint8))
    writer.release()
    capture = cv2.VideoCapture(str(path))
    ok, image = capture.read()
    capture.release()
    assert ok and (image.shape[1], image.shape[0]) == size, "the codec changed the size"


def size_warnings(caught) -> list[str]:
    return [str(w.message) for w in caught if "the calibration gives" in str(w.message)]


def test_an_image_folder_16_px_smaller_is_padded_at_the_right_and_bottom_with_one_warning(tmp_path):
    rng = np.random.default_rng(0)
    small = (CALIBRATED[0] - MAX_SIZE_PADDING, CALIBRATED[1] - MAX_SIZE_PADDING)
    written = write_folder(tmp_path, "a", small, rng)
    write_folder(tmp_path, "b", CALIBRATED, rng)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        frames = TakeFrames(tmp_path, {"a": CALIBRATED, "b": CALIBRATED})
        images = [frames.read(i) for i in range(N_FRAMES)]
    said = size_warnings(caught)
    assert len(said) == 1 and "camera 'a'" in said[0] and "64x44" in said[0] and "80x60" in said[0], said
    for image, original in zip(images, written, strict=True):
        a = image["a"]
        assert a.shape == (CALIBRATED[1], CALIBRATED[0], 3)
        np.testing.assert_array_equal(a[: small[1], : small[0]], original)  # pixel coordinates kept
        np.testing.assert_array_equal(a[small[1] :, : small[0]], np.repeat(original[-1:], 16, axis=0))
        np.testing.assert_array_equal(a[:, small[0] :], np.repeat(a[:, small[0] - 1 : small[0]], 16, axis=1))


def test_masks_are_padded_by_their_last_row_so_the_band_is_person_only_below_person(tmp_path):
    rng = np.random.default_rng(1)
    for name in ("a", "b"):
        write_folder(tmp_path, name, CALIBRATED, rng)
    small = (CALIBRATED[0], CALIBRATED[1] - 8)
    mask = np.zeros((small[1], small[0]), np.uint8)
    mask[30:, 20:30] = 255  # a leg that runs off the bottom of the frame
    mask[10:20, 50:60] = 255  # an arm inside it
    (tmp_path / "masks" / "a").mkdir(parents=True)
    for i in range(N_FRAMES):
        cv2.imwrite(str(tmp_path / "masks" / "a" / f"{i:06d}.png"), mask)
    with pytest.warns(UserWarning, match=r"camera 'a': .*masks.*80x52 px.*80x60"):
        frames = TakeFrames(tmp_path, {"a": CALIBRATED, "b": CALIBRATED})
    padded = frames.read_masks(1)["a"]
    assert padded.shape == (60, 80)
    band = padded[small[1] :]
    assert np.all(band[:, 20:30] == 255) and np.count_nonzero(band) == 8 * 10


@pytest.mark.parametrize(
    "size",
    [
        (CALIBRATED[0] - MAX_SIZE_PADDING - 1, CALIBRATED[1]),  # 17 px narrower
        (CALIBRATED[0], CALIBRATED[1] - MAX_SIZE_PADDING - 1),  # 17 px shorter
        (CALIBRATED[0] + 1, CALIBRATED[1]),  # 1 px wider
        (CALIBRATED[0], CALIBRATED[1] + 1),  # 1 px taller
        (CALIBRATED[0] - 8, CALIBRATED[1] + 1),  # narrower but taller
    ],
)
def test_an_image_folder_of_any_other_size_is_refused(tmp_path, size):
    rng = np.random.default_rng(2)
    write_folder(tmp_path, "a", size, rng)
    write_folder(tmp_path, "b", CALIBRATED, rng)
    with pytest.raises(ImageSizeMismatch, match=rf"camera 'a': .*000000\.png is {size[0]}x{size[1]} px"):
        TakeFrames(tmp_path, {"a": CALIBRATED, "b": CALIBRATED})


def test_a_later_frame_outside_the_rule_is_still_refused_when_read(tmp_path):
    rng = np.random.default_rng(3)
    write_folder(tmp_path, "a", (72, 52), rng)
    write_folder(tmp_path, "b", CALIBRATED, rng)
    cv2.imwrite(str(tmp_path / "images" / "a" / "000002.png"), frame(rng, (60, 52)))
    with pytest.warns(UserWarning, match="camera 'a'"):
        frames = TakeFrames(tmp_path, {"a": CALIBRATED, "b": CALIBRATED})
    assert frames.read(1)["a"].shape == (60, 80, 3)
    with pytest.raises(ImageSizeMismatch, match=r"000002\.png is 60x52"):
        frames.read(2)


def test_a_video_16_px_smaller_is_padded_with_one_warning(tmp_path):
    write_video(tmp_path, "a", (64, 44))
    write_video(tmp_path, "b", CALIBRATED)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with TakeFrames(tmp_path, {"a": CALIBRATED, "b": CALIBRATED}, scale=0.5) as frames:
            images = [frames.read(i) for i in range(N_FRAMES)]
    said = size_warnings(caught)
    assert len(said) == 1 and "camera 'a'" in said[0] and "a.avi is 64x44" in said[0], said
    assert all(im["a"].shape == (30, 40, 3) for im in images)  # padded, then scaled


@pytest.mark.parametrize(
    ("calibrated", "video"),
    # 17 px smaller; 1 px larger; 2 px larger (the codec keeps even sizes: odd ones are calibrated)
    [((81, 61), (64, 44)), ((79, 59), (80, 60)), ((80, 60), (82, 62))],
)
def test_a_video_of_any_other_size_is_refused(tmp_path, calibrated, video):
    write_video(tmp_path, "a", video)
    write_folder(tmp_path, "b", calibrated, np.random.default_rng(4))
    with pytest.raises(ImageSizeMismatch, match=rf"camera 'a': .*a\.avi is {video[0]}x{video[1]} px"):
        TakeFrames(tmp_path, {"a": calibrated, "b": calibrated})


def test_a_take_whose_frames_lost_their_bottom_rows_tracks_like_the_full_one(tmp_path):
    """The band below the frames is unknown; where the person is not in it, the result is the
    full take's to within the noise of the evidence (here: the person never reaches it)."""
    full = tmp_path / "full"
    synthesise_take(shipped_clip("walk"), full, cameras=3, size=(160, 120), frames=3, seed=5)
    cropped = Path(shutil.copytree(full, tmp_path / "cropped"))
    for kind in ("images", "masks", "background"):
        for f in (p for d in (cropped / kind).glob("*") for p in list_images(d)):
            cv2.imwrite(str(f), cv2.imread(str(f), cv2.IMREAD_UNCHANGED)[:-8])
    options = RunOptions(workers=1)
    track_take(full, tmp_path / "r_full", init_trc=full / "truth.trc", options=options)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        track_take(cropped, tmp_path / "r_cropped", init_trc=full / "truth.trc", options=options)
    said = size_warnings(caught)
    assert len(said) == 3, said  # one per camera, for the whole run
    assert all("padded by 0 px at the right and 8 px at the bottom" in m for m in said)
    a = read_trc(tmp_path / "r_full" / "keypoints.trc").points
    b = read_trc(tmp_path / "r_cropped" / "keypoints.trc").points
    assert np.max(np.linalg.norm(a - b, axis=-1)) < 2e-3  # metres
