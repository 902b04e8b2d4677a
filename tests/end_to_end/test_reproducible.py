"""Reproducible to the bit: the chamfer's exact distances, and so a take's q.csv, do not depend on
OpenCV's threads or on the process's memory state (``exact_distances``): the same take gives the
same q.csv in this process and on a Dask worker. Both tests fail without the snapping (OpenCV
5.1: the worker's q differed in its last digits from frame ~20 on)."""

from __future__ import annotations

import shutil
from importlib.util import find_spec
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy import ndimage

from tracker.evidence.chamfer import distance_to
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import track_take
from tracker.synth.clip import synthesise_take

#: Frames of the tracked take: the last-digit differences used to appear after 10-20 frames.
FRAMES = 32


@pytest.fixture
def opencv_threads():
    """Restores OpenCV's thread count after a test that changes it."""
    before = cv2.getNumThreads()
    yield
    cv2.setNumThreads(before)


def test_exact_distances_are_the_same_bits_whatever_opencv_threads_and_memory(opencv_threads):
    rng = np.random.default_rng(7)
    masks = [
        (rng.random((rng.integers(40, 200), rng.integers(40, 300))) < rng.choice([0.01, 0.001])) * 255
        for _ in range(6)
    ]
    masks = [m.astype(np.uint8) for m in masks]
    for m in masks:
        m[0, 0] = 255  # at least one feature
    cv2.setNumThreads(1)
    reference = [distance_to(m) for m in masks]
    junk = []
    for threads in (1, 2, 3):
        cv2.setNumThreads(threads)
        for k in range(4 * len(masks)):
            junk.append(np.empty(int(rng.integers(1, 50_000)), np.uint8))  # other memory state
            assert np.array_equal(distance_to(masks[k % len(masks)]), reference[k % len(masks)])
    # and they are the correctly rounded square roots of the exact squared distances
    for m, d in zip(masks, reference, strict=True):
        squared = ndimage.distance_transform_edt(m == 0) ** 2
        assert np.array_equal(d, np.sqrt(np.rint(squared).astype(np.float32)))


@pytest.fixture(scope="module")
def kick_take(tmp_path_factory) -> Path:
    """A 32-frame kick, 3 cameras 160x120, with masks and its truth as init.trc."""
    take = tmp_path_factory.mktemp("repro") / "kick"
    synthesise_take("kick", take, cameras=3, size=(160, 120), frames=FRAMES, seed=3)
    shutil.copy(take / "truth.trc", take / "init.trc")
    return take


@pytest.mark.skipif(
    find_spec("distributed") is None, reason='dask[distributed] is not installed (pip install -e ".[batch]")'
)
def test_q_csv_is_the_same_bytes_on_a_dask_worker(kick_take, tmp_path):
    from distributed import Client, LocalCluster

    options = RunOptions()  # tracker track's defaults: 2 evidence threads
    track_take(kick_take, tmp_path / "here", init_trc=kick_take / "init.trc", options=options)
    with (
        LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=None) as cluster,
        Client(cluster) as client,
    ):
        client.submit(
            track_take, kick_take, tmp_path / "there", init_trc=kick_take / "init.trc", options=options
        ).result()
    here = (tmp_path / "here" / "q.csv").read_bytes()
    assert here.count(b"\n") == FRAMES + 1
    assert here == (tmp_path / "there" / "q.csv").read_bytes()
