"""Long takes in chunks (tracker.pipeline.chunks): planning, chunk takes, stitching, and batch --chunk."""

from __future__ import annotations

import shutil
from importlib.util import find_spec
from pathlib import Path

import numpy as np
import pytest

from tracker.cli import main
from tracker.errors import OptionError
from tracker.io.qcsv import read_q_csv
from tracker.io.results import read_results
from tracker.io.take import open_take
from tracker.io.trc import read_trc
from tracker.pipeline.chunks import chunk_take, plan_chunks, track_chunked
from tracker.pipeline.evaluation import LOST_MM, evaluate_run
from tracker.pipeline.track_take import track_take

FRAMES = 30
CHUNK, OVERLAP = 12, 5  # spans (0, 17), (12, 30): one seam in frames 12-16


@pytest.fixture(scope="module")
def long_take(tmp_path_factory) -> Path:
    """A 30-frame synthetic walk (3 cameras, 160x120), its truth.trc as init.trc."""
    take = tmp_path_factory.mktemp("long") / "walk"
    args = ["synth", "--motion", "walk", "--cameras", "3", "--size", "160x120", "--frames", str(FRAMES)]
    assert main([*args, "--out", str(take), "--quiet"]) == 0
    shutil.copy(take / "truth.trc", take / "init.trc")
    return take


@pytest.fixture(scope="module")
def sequential(long_take, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("seq") / "result"
    track_take(long_take, out, init_trc=long_take / "init.trc")
    return out


def test_plan_chunks_overlaps_each_chunk_into_the_next():
    assert plan_chunks(700, 175) == [(0, 185), (175, 360), (350, 535), (525, 700)]
    assert plan_chunks(30, CHUNK, OVERLAP) == [(0, 17), (12, 30)]  # a 6-frame tail joins chunk 1
    assert plan_chunks(20, 20, 5) == [(0, 20)]


def test_plan_chunks_refuses_a_chunk_shorter_than_twice_the_overlap():
    with pytest.raises(OptionError, match="chunk"):
        plan_chunks(100, 9, 5)


def test_chunk_take_holds_the_takes_frames_renumbered(long_take, tmp_path):
    view = chunk_take(long_take, 7, 11, tmp_path / "chunk")
    with open_take(view) as chunk, open_take(long_take) as whole:
        assert chunk.take.n_frames == 4 and chunk.take.rig.names == whole.take.rig.names
        assert chunk.take.rate == whole.take.rate
        for i in range(4):
            images, masks = chunk.frames.read(i), chunk.frames.read_masks(i)
            for name, image in whole.frames.read(7 + i).items():
                assert np.array_equal(images[name], image)
            for name, mask in whole.frames.read_masks(7 + i).items():
                assert np.array_equal(masks[name], mask)


def test_chunked_and_sequential_tracking_agree(long_take, sequential, tmp_path):
    out = tmp_path / "chunked"
    summary, seams = track_chunked(long_take, out, CHUNK, overlap=OVERLAP, init_trc=long_take / "init.trc")
    assert summary["frames"] == FRAMES and len(seams) == 1
    (seam,) = seams
    assert 12 <= seam.frame <= 16
    _, q_chunked, _ = read_q_csv(out / "q.csv")
    _, q_seq, _ = read_q_csv(sequential / "q.csv")
    # before the seam, chunk 0 is the sequential run itself (same start, same frames)
    assert np.array_equal(q_chunked[: seam.frame], q_seq[: seam.frame])
    truth = read_trc(long_take / "truth.trc")
    chunked, seq = read_results(out), read_results(sequential)
    # after it, chunk 1 restarted from the truth at frame 12 and tracks on its own. At 160x120
    # with 3 cameras a run is coarse (MPJPE ~12 mm, frames up to ~25 mm), so the two runs may
    # differ by some tens of mm on a frame: the bounds are the evaluation's "lost" frame (30 mm)
    # between them, and 5 mm between their MPJPEs (measured: 2.4 mm, frames up to 24 mm apart)
    diff_mm = 1e3 * np.linalg.norm(chunked.keypoints - seq.keypoints, axis=2).mean(axis=1)
    assert diff_mm.max() < LOST_MM
    assert abs(evaluate_run(chunked, truth).mpjpe_mm - evaluate_run(seq, truth).mpjpe_mm) < 5.0
    assert seam.worst_mm < 20.0  # the jump the seam puts in the motion (measured: 12 mm)
    for name in ("keypoints.trc", "frames.csv", "body.urdf", "calibration.toml", "run.json", "chunks.json"):
        assert (out / name).is_file()


@pytest.mark.skipif(
    find_spec("distributed") is None, reason='dask[distributed] is not installed (pip install -e ".[batch]")'
)
def test_batch_chunk_stitches_a_long_take_and_a_rerun_skips_it(long_take, tmp_path):
    root = tmp_path / "root"
    shutil.copytree(long_take, root / "walk")
    out = tmp_path / "out"
    args = ["batch", str(root), "--out", str(out), "--chunk", str(CHUNK), "--overlap", str(OVERLAP)]
    assert main([*args, "--n-workers", "2", "--quiet"]) == 0
    from tracker.pipeline.batch import read_batch_csv

    (row,) = read_batch_csv(out / "batch.csv")
    assert (row["status"], row["run"], row["frames"]) == ("done", "tracked in 2 chunks", str(FRAMES))
    assert float(row["seam_mm"]) < 20.0
    assert main([*args, "--n-workers", "2", "--quiet"]) == 0
    (row,) = read_batch_csv(out / "batch.csv")
    assert row["status"] == "skipped"


def test_automatic_start_chunks_wait_for_chunk_0s_body(long_take, tmp_path, monkeypatch):
    import tracker.pipeline.chunks as chunks

    calls = []
    monkeypatch.setattr(chunks, "track_chunk", lambda *a, **k: calls.append((a[2], k.get("body_urdf"))))
    monkeypatch.setattr(chunks, "stitch", lambda *a, **k: [])
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "summary.json").write_text("{}")
    chunks.track_chunked(long_take, tmp_path / "out", CHUNK, overlap=OVERLAP)
    body = chunks.chunk_dir(tmp_path / "out", 0) / "result" / "body.urdf"
    # chunk 0 first (its automatic start scales the body), then every chunk; the later ones
    # start with chunk 0's body (tracked again, chunk 0 is skipped as finished)
    assert calls == [(0, None), (0, None), (1, body)]


def test_later_chunks_neither_scale_nor_calibrate_chunk_0s_body(long_take, tmp_path, monkeypatch):
    import tracker.pipeline.track_take as run
    from tracker.body import Body
    from tracker.pipeline.chunks import track_chunk

    urdf = tmp_path / "chunk0_body.urdf"
    urdf.write_text(Body.from_urdf().description.xml)
    seen = {}
    monkeypatch.setattr(run, "track_take", lambda *a, **k: seen.update(k) or {})
    track_chunk(long_take, tmp_path / "out", 1, (CHUNK, 2 * CHUNK), body_urdf=urdf)
    assert "body" in seen and "init_q" not in seen
    assert seen["options"].scale is False and seen["options"].calibrate == "off"


def test_chunk_take_of_a_video_take_decodes_the_same_pixels(long_take, tmp_path):
    import cv2

    videos = tmp_path / "video_take"
    (videos / "videos").mkdir(parents=True)
    shutil.copy(long_take / "calibration.toml", videos / "calibration.toml")
    with open_take(long_take) as whole:
        for name in whole.take.rig.names:
            first = whole.frames.read_camera(name, 0)
            size = (first.shape[1], first.shape[0])
            writer = cv2.VideoWriter(
                str(videos / "videos" / f"{name}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30, size
            )
            for i in range(12):
                writer.write(whole.frames.read_camera(name, i))
            writer.release()
    view = chunk_take(videos, 7, 11, tmp_path / "chunk")
    with open_take(view) as chunk, open_take(videos) as whole:
        assert chunk.take.n_frames == 4 and not chunk.take.videos
        for i in range(4):
            for name, image in whole.frames.read(7 + i).items():  # decoded as tracker track does
                assert np.array_equal(chunk.frames.read(i)[name], image)
