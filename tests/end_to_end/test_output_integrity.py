"""Nothing lost, nothing silently corrupted (issue 27, part 1): stderr survives the segmenter's
threads, a result folder belongs to one run at a time, --resume refuses a broken folder and is
exact on the segmenter's video mode, --force clears what the tracker wrote (and only that), and
an interrupted run's summary.json counts the rows of its CSVs.

Synthetic takes are 160x120 with 3 cameras; the segmenter's (extra ``video``) 320x240 with
clutter and no masks, so that the segmenter gives the silhouettes.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tracker.cli import main
from tracker.evidence import segmenter
from tracker.io.results import read_results

REPO = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
#: a fresh process running ``tracker ARGS`` with Ctrl-C raising KeyboardInterrupt even when the
#: test runner was started with SIGINT ignored (a background job), which the child would inherit
CLI = (
    "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "from tracker.cli import main; sys.exit(main(sys.argv[1:]))"
)

needs_video = pytest.mark.skipif(
    not segmenter.available(), reason='needs the segmenter: pip install -e ".[video]" (.ci/run installs it)'
)


def _start(*args) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", CLI, *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV)  # fmt: skip


def _rows(path: Path) -> int:
    """Complete data rows of a CSV (its header not counted)."""
    return max(0, path.read_bytes().count(b"\n") - 1) if path.is_file() else 0


@pytest.fixture(scope="module")
def long_take(tmp_path_factory):
    """3 cameras 160x120, 60 frames of the looped walk (long enough to stop a run part-way)."""
    from tracker.synth.clip import shipped_clip, synthesise_take

    out = tmp_path_factory.mktemp("long") / "take"
    synthesise_take(shipped_clip("walk"), out, cameras=3, size=(160, 120), frames=60, loop=2, seed=1,
                    progress=False)  # fmt: skip
    return out


@pytest.fixture(scope="module")
def short_result(long_take, tmp_path_factory):
    """An unbroken 5-frame result of ``long_take``."""
    out = tmp_path_factory.mktemp("short") / "result"
    args = ["track", long_take, "--init", long_take / "truth.trc", "--out", out, "--frames", "5", "--quiet"]
    assert main([str(a) for a in args]) == 0
    return out


# --- 1. stderr after the segmenter ran in two threads -------------------------------------------


@pytest.fixture(scope="module")
def video_take(tmp_path_factory):
    """3 cameras 320x240, 6 frames of the walk, clutter, no masks, no empty scene: the
    segmenter's silhouettes (as in tests/end_to_end/test_real_video.py, smaller)."""
    from tracker.body import Body
    from tracker.camera.rig import Rig
    from tracker.ik import fit_sequence
    from tracker.io.trc import read_trc, write_trc
    from tracker.synth.clip import shipped_clip
    from tracker.synth.scene import SynthOptions
    from tracker.synth.writer import write_synthetic_take

    trc = read_trc(shipped_clip("walk"))
    trc = trc.first(6)
    body, qs, _ = fit_sequence(Body.from_urdf(), trc, restart=None)
    take = tmp_path_factory.mktemp("video") / "take"
    write_synthetic_take(
        take, body, qs, Rig.ring(3, (320, 240)), rate=30, options=SynthOptions(clutter=10, masks=False)
    )
    write_trc(take / "init.trc", trc.names, trc.points[:1], rate=trc.rate)
    return take


#: The child of the stderr test: segments blank images in four threads at once (every call
#: silences fd 2: nobody is found), runs ``tracker track --workers 2`` on the segmenter, then
#: says where its fd 2 points and writes a marker to sys.stderr.
STDERR_CHILD = """
import os, sys, threading
import numpy as np
from tracker.evidence.segmenter import MediaPipeSegmenter
from tracker.cli import main

models = [MediaPipeSegmenter() for _ in range(4)]
blank = np.zeros((96, 96, 3), np.uint8)
threads = [threading.Thread(target=lambda m=m: [m.detect(blank) for _ in range(8)]) for m in models]
for t in threads:
    t.start()
for t in threads:
    t.join()
print("after threads:", os.readlink("/proc/self/fd/2"), flush=True)
take, out = sys.argv[1:3]
rc = main(["track", take, "--init", take + "/init.trc", "--out", out, "--silhouettes", "segmenter",
           "--workers", "2", "--frames", "2", "--quiet"])
print("after track:", rc, os.readlink("/proc/self/fd/2"), flush=True)
print("MARKER: stderr reaches the terminal", file=sys.stderr, flush=True)
"""


@needs_video
def test_stderr_still_reaches_the_terminal_after_the_segmenter_ran_in_two_workers(video_take, tmp_path):
    """A save-and-restore of fd 2 per call, in several threads at once, left it on /dev/null for
    the rest of the run: no warnings, no progress bar, no Ctrl-C message."""
    take = tmp_path / "take"
    shutil.copytree(video_take, take)
    (take / "images" / "cam1" / "000001.png").write_bytes(b"not a png")  # a warning, after segmenting
    child = subprocess.run([sys.executable, "-c", STDERR_CHILD, str(take), str(tmp_path / "r")],
                           capture_output=True, text=True, env=ENV, timeout=300)  # fmt: skip
    assert child.returncode == 0, child.stderr[-2000:]
    lines = dict(line.split(":", 1) for line in child.stdout.splitlines() if ":" in line)
    assert "/dev/null" not in lines["after threads"], child.stdout
    assert lines["after track"].split()[0] == "0" and "/dev/null" not in lines["after track"], child.stdout
    assert "camera 'cam1': frame 1 unreadable" in child.stderr  # printed by the run, after frame 0
    assert child.stderr.rstrip().endswith("MARKER: stderr reaches the terminal"), child.stderr[-2000:]
    # MediaPipe's own start-up and first-landmark lines stay off it
    assert "W0000" not in child.stderr and "landmark_projection" not in child.stderr


def test_native_stderr_silencing_nests_across_threads_and_restores_fd_2(capfd):
    """The silencing is process-wide (one fd 2): overlapping blocks leave it as it was."""
    import threading

    from tracker.util import native_stderr

    before = os.readlink(f"/proc/{os.getpid()}/fd/2")
    gate = threading.Barrier(2)

    def block(first: bool):
        with native_stderr.silenced():
            gate.wait()  # both inside: the one that entered first leaves first
            if not first:
                time.sleep(0.05)

    threads = [threading.Thread(target=block, args=(k == 0,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert native_stderr.depth() == 0
    assert os.readlink(f"/proc/{os.getpid()}/fd/2") == before
    os.write(2, b"still here\n")
    assert "still here" in capfd.readouterr().err


# --- 2. one run per result folder; --resume checks the folder ------------------------------------


def test_a_second_run_into_the_same_out_refuses_in_one_line(long_take, tmp_path):
    """The second run (even with --force or --resume) refuses while the first holds the folder;
    the first finishes with an intact result."""
    out = tmp_path / "r"
    first = _start("track", long_take, "--init", long_take / "truth.trc", "--out", out, "--quiet")
    try:
        deadline = time.monotonic() + 120
        while _rows(out / "q.csv") < 2 and first.poll() is None and time.monotonic() < deadline:
            time.sleep(0.005)
        assert first.poll() is None, "the first run ended before the second could start"
        first.send_signal(signal.SIGSTOP)  # holds the folder, writes nothing meanwhile
        others = [
            _start("track", long_take, "--init", long_take / "truth.trc", "--out", out, flag, "--quiet")
            for flag in ("--force", "--resume")
        ]
        for other in others:
            _, err = other.communicate(timeout=120)
            assert other.returncode == 2, err
            lines = [ln for ln in err.splitlines() if ln.strip()]
            assert len(lines) == 1, err
            assert f"{out}: another tracker run (process {first.pid}) is writing into this folder" in lines[0]
    finally:
        first.send_signal(signal.SIGCONT)
    _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    result = read_results(out)
    assert len(result.frames) == 60 and list(result.frames) == list(range(60))
    assert result.summary["frames"] == 60 and _rows(out / "frames.csv") == 60
    assert not (out / ".lock").exists()


def _resume(take: Path, out: Path, capsys) -> tuple[int, str]:
    code = main(["track", str(take), "--out", str(out), "--resume", "--frames", "6", "--quiet"])
    return code, capsys.readouterr().err


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        ("q_fields", r"q.csv: line 3: 53 fields, the header has 43"),
        ("q_frame", r"q.csv: line 4: frame 382353, expected 2 \(frames are consecutive from 0\)"),
        ("frames_short", r"the result files disagree on the frames they hold \(q.csv 5, frames.csv 3, keypoints.trc 5\)"),
        ("trc_fields", r"keypoints.trc: line 8: 40 fields, the header's 17 markers make 53"),
        ("frames_missing", r"frames.csv: missing beside .*q.csv \(5 frames\)"),
    ],
)  # fmt: skip
def test_resume_refuses_a_broken_result_folder_naming_the_file_and_line(
    damage, message, long_take, short_result, tmp_path, capsys
):
    out = tmp_path / "r"
    shutil.copytree(short_result, out)
    q = (out / "q.csv").read_text().splitlines(keepends=True)
    if damage == "q_fields":  # two runs' rows run together
        q[2] = q[2].rstrip("\r\n") + ",1.0" * 10 + "\r\n"
    elif damage == "q_frame":
        q[3] = "382353" + q[3][q[3].index(",") :]
    if damage.startswith("q_"):
        (out / "q.csv").write_text("".join(q), newline="")
    if damage == "frames_short":
        rows = (out / "frames.csv").read_text().splitlines(keepends=True)
        (out / "frames.csv").write_text("".join(rows[:4]), newline="")
    if damage == "frames_missing":
        (out / "frames.csv").unlink()
    if damage == "trc_fields":
        lines = (out / "keypoints.trc").read_text().splitlines(keepends=True)
        lines[7] = "\t".join(lines[7].split("\t")[:40]) + "\n"
        (out / "keypoints.trc").write_text("".join(lines))
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    code, err = _resume(long_take, out, capsys)
    assert code == 2
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("tracker track: error: ")
    import re

    assert re.search(message, lines[0]), lines[0]
    assert "--force" in lines[0]
    # nothing was moved or rewritten
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    assert not (out / ".resume").exists()


def test_resume_still_takes_a_run_cut_in_the_middle_of_a_row(long_take, short_result, tmp_path, capsys):
    """An interruption leaves the last row half written, in one file or in several: that is no
    fault, the frame is tracked again."""
    out = tmp_path / "r"
    shutil.copytree(short_result, out)
    q = (out / "q.csv").read_bytes()
    (out / "q.csv").write_bytes(q[: len(q) - 40])  # frame 4 cut off
    code, err = _resume(long_take, out, capsys)
    assert code == 0, err
    assert list(read_results(out).frames) == list(range(6))


# --- 4. --force clears the tracker's files only ---------------------------------------------------


def test_force_removes_every_file_the_tracker_wrote_and_keeps_the_users_own(
    long_take, short_result, tmp_path
):
    out = tmp_path / "r"
    shutil.copytree(short_result, out)
    stale = ["keypoints2d.csv", "tracking.png", "motion.bvh", "markers.trc", "body.osim"]
    for name in stale:  # a previous run's detections (a segmenter run), eval's plot, exports
        (out / name).write_text("stale\n")
    (out / ".resume").mkdir()
    (out / ".resume" / "q.csv").write_text("frame,time\n")
    (out / "notes.txt").write_text("mine\n")
    (out / "mine").mkdir()
    (out / "mine" / "q.csv").write_text("not the tracker's\n")
    assert main(["track", str(long_take), "--init", str(long_take / "truth.trc"), "--out", str(out),
                 "--frames", "2", "--force", "--quiet"]) == 0  # fmt: skip
    for name in stale:
        assert not (out / name).exists(), name
    assert not (out / ".resume").exists() and not (out / ".lock").exists()
    assert (out / "notes.txt").read_text() == "mine\n"
    assert (out / "mine" / "q.csv").read_text() == "not the tracker's\n"
    assert _rows(out / "q.csv") == 2 and json.loads((out / "summary.json").read_text())["frames"] == 2


def test_resume_and_force_together_are_refused(long_take, short_result, tmp_path, capsys):
    out = tmp_path / "r"
    shutil.copytree(short_result, out)
    assert main(["track", str(long_take), "--out", str(out), "--resume", "--force", "--quiet"]) == 2
    assert "--resume continues the run there, --force starts it again: give one" in capsys.readouterr().err


# --- 5. an interrupted run's summary --------------------------------------------------------------


def test_an_interrupted_run_leaves_a_summary_that_counts_the_rows_written(long_take, tmp_path):
    out = tmp_path / "r"
    run = _start("track", long_take, "--init", long_take / "truth.trc", "--out", out, "--quiet")
    deadline = time.monotonic() + 120
    while _rows(out / "q.csv") < 3 and run.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    assert run.poll() is None, "the run ended before it could be interrupted"
    run.send_signal(signal.SIGINT)
    _, err = run.communicate(timeout=120)
    assert run.returncode == 130, err
    assert "tracker track: interrupted (outputs so far are complete)" in err
    frames = json.loads((out / "summary.json").read_text())["frames"]
    assert 3 <= frames < 60
    assert frames == _rows(out / "q.csv") == _rows(out / "frames.csv")
    assert read_results(out).keypoints.shape[0] == frames
    assert not (out / ".lock").exists()


# --- 3. --resume on the segmenter's video mode ----------------------------------------------------


@pytest.fixture(scope="module")
def segmenter_models_once(video_take):
    """The run's models (2 image-mode, 1 video-mode per camera), made once for the module: each
    run gets them with the video-mode ones reset, which is how a fresh model starts (made anew,
    they cost ~1 s each here)."""
    from tracker.pipeline.options import RunOptions
    from tracker.track.segmenter_loop import segmenter_models

    models, trackers = segmenter_models(RunOptions(workers=2), ("cam0", "cam1", "cam2"))

    def fresh(options, cameras):
        assert tuple(cameras) == tuple(trackers)
        for model in trackers.values():
            model.reset()
        return models, trackers

    return fresh


@needs_video
def test_resume_on_the_segmenters_video_mode_is_the_unbroken_run(
    video_take, segmenter_models_once, tmp_path, monkeypatch
):
    """Its detections depend on the calls before; a resumed run makes them again from the last
    key frame, as the unbroken run did. Key frames every 3 frames here (1 and 4; 50 by default):
    the resume at frame 3 replays frames 1 and 2, and both runs start afresh at frame 4."""
    from tracker.evidence import segmented
    from tracker.pipeline import frame_loop
    from tracker.pipeline.options import RunOptions
    from tracker.pipeline.track_take import track_take

    monkeypatch.setattr(frame_loop, "segmenter_models", segmenter_models_once)
    monkeypatch.setattr(
        frame_loop, "close_segmenter_models", lambda segmenters: None
    )  # the module's, kept open
    monkeypatch.setattr(segmented, "KEY_EVERY", 3, raising=False)
    options = RunOptions(workers=2, silhouettes="segmenter")

    def run(out, frames, resume=False):
        init = None if resume else video_take / "init.trc"
        track_take(video_take, out, init_trc=init, frames=frames, resume=resume, options=options)
        return (out / "q.csv").read_bytes(), (out / "keypoints2d.csv").read_bytes()

    unbroken = run(tmp_path / "unbroken", 6)
    assert unbroken[1].count(b"\n") > 12  # the segmenter found the subject (a header and detections)
    run(tmp_path / "resumed", 3)
    assert run(tmp_path / "resumed", 6, resume=True) == unbroken
