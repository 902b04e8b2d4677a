"""tracker batch: take discovery, a shared session calibration, and Dask runs (tracker.pipeline.batch)."""

from __future__ import annotations

import shutil
from importlib.util import find_spec
from pathlib import Path

import pytest

from tracker.cli import main
from tracker.errors import FormatError, TrackerError
from tracker.io.take_calibration import calibration_path
from tracker.pipeline.batch import (
    BATCH_FIELDS,
    TakeJob,
    _check_cluster,
    find_takes,
    read_batch_csv,
    run_batch,
)
from tracker.pipeline.worker import result_state

needs_dask = pytest.mark.skipif(
    find_spec("distributed") is None, reason='dask[distributed] is not installed (pip install -e ".[batch]")'
)

FRAMES = 5


@pytest.fixture(scope="module")
def sources(tmp_path_factory) -> Path:
    """Two tiny synthetic takes (3 cameras, 160x120, 5 frames), written once."""
    src = tmp_path_factory.mktemp("sources")
    for motion in ("walk", "kick"):
        args = ["synth", "--motion", motion, "--cameras", "3", "--size", "160x120"]
        assert main([*args, "--frames", str(FRAMES), "--out", str(src / motion), "--quiet"]) == 0
    return src


def _session(sources: Path, root: Path) -> Path:
    """Pose2Sim's layout: root/calibration/ shared by root/P01/walk and root/P02/kick (each
    with an init.trc)."""
    (root / "calibration").mkdir(parents=True)
    for motion, name in (("walk", "P01/walk"), ("kick", "P02/kick")):
        take = root / name
        shutil.copytree(sources / motion, take)
        shutil.copy(take / "truth.trc", take / "init.trc")
        (take / "calibration.toml").replace(root / "calibration" / "calibration.toml")
    return root


@pytest.fixture
def session(sources, tmp_path) -> Path:
    return _session(sources, tmp_path / "session")


def test_calibration_path_finds_a_session_calibration_above_the_take(session):
    assert (
        calibration_path(session / "P01" / "walk") == (session / "calibration" / "calibration.toml").resolve()
    )


def test_calibration_path_refuses_an_ambiguous_session_calibration(session):
    shutil.copy(session / "calibration" / "calibration.toml", session / "calibration" / "other.toml")
    with pytest.raises(FormatError, match="must hold one"):
        calibration_path(session / "P01" / "walk")


def test_find_takes_lists_each_take_with_its_start_and_skips_out(session, tmp_path):
    out = session / "results"
    shutil.copytree(session / "P01", out / "P01")  # a result folder inside ROOT is not a take
    (session / "P02" / "kick" / "init.trc").unlink()
    jobs = find_takes(session, out)
    assert [(j.name, j.start, j.problem) for j in jobs] == [
        ("P01/walk", "init.trc", None),
        ("P02/kick", "auto", None),
    ]
    assert jobs[0].out_dir == out.resolve() / "P01" / "walk"


def test_find_takes_reports_a_take_without_calibration(sources, tmp_path):
    shutil.copytree(sources / "walk", tmp_path / "root" / "lone")
    (tmp_path / "root" / "lone" / "calibration.toml").unlink()
    (job,) = find_takes(tmp_path / "root", tmp_path / "out")
    assert job.problem is not None and "no calibration" in job.problem


def test_result_state_tells_finished_partial_and_new(tmp_path):
    out = tmp_path / "r"
    assert result_state(out, 5) == "new"
    out.mkdir()
    (out / "body.urdf").write_text("<robot/>")
    (out / "q.csv").write_text("frame,time\n0,0\n1,0\n")
    assert result_state(out, 5) == "partial"
    (out / "q.csv").write_text("frame,time\n" + "".join(f"{i},0\n" for i in range(5)))
    (out / "summary.json").write_text('{"frames": 5}')
    assert result_state(out, 5) == "finished"
    assert result_state(out, 6) == "partial"


@pytest.fixture(scope="module")
def client():
    pytest.importorskip(
        "distributed", reason='dask[distributed] is not installed (pip install -e ".[batch]")'
    )
    from distributed import Client, LocalCluster

    with (
        LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster,
        Client(cluster) as c,
    ):
        yield c


@needs_dask
def test_batch_gives_q_csv_byte_identical_to_track(session, tmp_path):
    out = tmp_path / "out"
    assert main(["batch", str(session), "--out", str(out), "--n-workers", "2", "--quiet"]) == 0
    rows = read_batch_csv(out / "batch.csv")
    assert tuple(rows[0]) == BATCH_FIELDS
    assert [(r["take"], r["status"], r["frames"], r["start"]) for r in rows] == [
        ("P01/walk", "done", str(FRAMES), "init.trc"),
        ("P02/kick", "done", str(FRAMES), "init.trc"),
    ]
    for name in ("P01/walk", "P02/kick"):
        take = session / name
        single = tmp_path / "single" / name
        assert (
            main(["track", str(take), "--init", str(take / "init.trc"), "--out", str(single), "--quiet"]) == 0
        )
        assert (out / name / "q.csv").read_bytes() == (single / "q.csv").read_bytes()
        for f in ("keypoints.trc", "body.urdf", "calibration.toml", "summary.json", "run.json"):
            assert (out / name / f).is_file()


@needs_dask
def test_a_broken_take_is_retried_then_failed_while_the_other_finishes(session, tmp_path, client):
    (session / "P02" / "kick" / "init.trc").write_text("not a trc\n")
    report = run_batch(session, tmp_path / "out", client=client, progress=False)
    by_take = {r["take"]: r for r in read_batch_csv(report.csv_path)}
    assert by_take["P01/walk"]["status"] == "done"
    assert by_take["P02/kick"]["status"] == "failed"
    assert by_take["P02/kick"]["attempts"] == "2"  # sent once more before giving up
    assert "init.trc" in by_take["P02/kick"]["error"] and "\n" not in by_take["P02/kick"]["error"]


@needs_dask
def test_a_rerun_skips_the_finished_take_and_resumes_the_interrupted_one(session, tmp_path, client):
    out = tmp_path / "out"
    run_batch(session, out, client=client, progress=False)
    walk, kick = out / "P01" / "walk", out / "P02" / "kick"
    walk_q, kick_q = (walk / "q.csv").read_bytes(), (kick / "q.csv").read_bytes()
    walk_mtime = (walk / "q.csv").stat().st_mtime_ns
    for name in ("q.csv", "frames.csv"):  # kick interrupted after its frame 2
        lines = (kick / name).read_bytes().splitlines(keepends=True)
        (kick / name).write_bytes(b"".join(lines[:4]))
    trc = (kick / "keypoints.trc").read_bytes().splitlines(keepends=True)
    (kick / "keypoints.trc").write_bytes(b"".join(trc[:9]))  # --resume checks the files agree
    report = run_batch(session, out, client=client, progress=False)
    by_take = {r["take"]: r for r in report.rows}
    assert (by_take["P01/walk"]["status"], by_take["P01/walk"]["run"]) == ("skipped", "skipped")
    assert (walk / "q.csv").stat().st_mtime_ns == walk_mtime
    assert (by_take["P02/kick"]["status"], by_take["P02/kick"]["run"]) == ("done", "resumed from frame 3")
    assert (kick / "q.csv").read_bytes() == kick_q  # --resume's exactness
    assert (walk / "q.csv").read_bytes() == walk_q


@needs_dask
def test_submit_check_names_a_path_the_workers_cannot_reach(tmp_path, client):
    missing = tmp_path / "elsewhere" / "take"
    job = TakeJob("take", missing, tmp_path / "out" / "take")
    (tmp_path / "out").mkdir()
    with pytest.raises(TrackerError, match=f"cannot reach {missing}"):
        _check_cluster(client, [job], tmp_path / "out", wait_s=10)


@needs_dask
def test_long_takes_go_to_different_workers_whatever_their_order(tmp_path, monkeypatch):
    """Tasks are sent one per worker thread as workers free up (Dask alone hands a 1-thread
    worker two tasks at once: measured, tasks of 3, 0.5, 3, 0.5 s took 5.9 s on 2 workers)."""
    import time

    from distributed import Client, LocalCluster, get_worker

    import tracker.pipeline.batch as batch

    for name in ("a_long", "b_short", "c_long", "d_short"):
        (tmp_path / "root" / name / "images").mkdir(parents=True)
        (tmp_path / "root" / name / "calibration.toml").write_text("")

    def fake_task(job, options, frames, one_thread):
        time.sleep(1.0 if "long" in job.name else 0.2)
        return {"take": job.name, "start": job.start, "status": "done", "worker": get_worker().address}

    monkeypatch.setattr(batch, "run_take_task", fake_task)
    with (
        # no memory limit: in-process workers measure the test process's memory, which an
        # earlier test's peak may hold above Dask's pause threshold (the tasks then never run)
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None, memory_limit=0
        ) as cluster,
        Client(cluster) as client,
    ):
        report = batch.run_batch(tmp_path / "root", tmp_path / "out", client=client, progress=False)
    ran = {r["take"]: r["worker"] for r in report.rows}
    assert [r["status"] for r in report.rows] == ["done"] * 4
    assert ran["a_long"] != ran["c_long"]
