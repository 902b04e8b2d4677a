"""Understandable output (issue 27, section 3): the first run's compilation said once, next:
lines that paste into a shell, resume messages and run.json, error wording, a closed pipe,
tracker batch --init, and the docs bullets. One group of tests per bullet, in its order.

Takes are tiny (3 cameras, 160x120, 4 frames); the subprocess tests compile one small kernel
(the background test, ~0.5 s) into an empty NUMBA_CACHE_DIR.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
from importlib.util import find_spec
from pathlib import Path

import numpy as np
import pytest

from tracker.cli import main
from tracker.cli.kernels import fallback_cache_dir
from tracker.cli.main import OPTION_FLAGS
from tracker.cli.messages import prepare_demo_out
from tracker.io.trc import read_trc, write_trc
from tracker.synth.clip import shipped_clip, synthesise_take

REPO = Path(__file__).resolve().parents[2]
FRAMES = 4


@pytest.fixture(scope="module")
def clean_take(tmp_path_factory):
    out = tmp_path_factory.mktemp("messages") / "my take"  # a space: next: lines must quote it
    synthesise_take(shipped_clip("walk"), out, cameras=3, size=(160, 120), frames=FRAMES, seed=1)
    return out


@pytest.fixture
def take(clean_take, tmp_path):
    return Path(shutil.copytree(clean_take, tmp_path / "my take"))


def _env(**extra) -> dict:
    return {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""), **extra}


def _next_argv(text: str) -> list[list[str]]:
    """The argv of every ``next:`` line of ``text`` (as a shell reads it: the ``#`` comment out)."""
    lines = [ln for ln in text.splitlines() if ln.startswith("next: ")]
    return [shlex.split(ln.removeprefix("next: "), comments=True) for ln in lines]


def _track(take, out, *extra) -> int:
    return main(["track", str(take), "--out", str(out), "--quiet", "--workers", "1", *extra])


# 1. the first run's compilation -----------------------------------------------------------------

#: A tracking command whose run compiles one small kernel (the background test) and prints a line.
FAKE_TRACK = """
import sys
import numpy as np
import tracker.cli.parser as parser
from tracker.cli.kernels import is_cold

def fake_track(args):
    from tracker.evidence.segment_kernel import foreground
    u8 = np.zeros((2, 2, 1), np.uint8)
    f32 = np.zeros((2, 2), np.float32)
    foreground(u8, u8, u8, u8, f32, f32, np.float32(0.5), np.float32(1.0), True)
    print("tracked")
    return 0

cold = is_cold()
parser.cmd_track = fake_track
from tracker.cli.main import main
status = main(["track", "take", "--out", "result", "--quiet"])
print("cold" if cold else "warm")
sys.exit(status)
"""


def test_the_kernel_compilation_is_said_with_a_cold_cache_and_not_with_a_warm_one(tmp_path):
    env = _env(NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    runs = [subprocess.run([sys.executable, "-c", FAKE_TRACK], capture_output=True, text=True, env=env,
                           timeout=300) for _ in range(2)]  # fmt: skip
    for run in runs:
        assert run.returncode == 0, run.stderr
    cold, warm = runs
    said = [ln for ln in cold.stderr.splitlines() if "compiling the kernels" in ln]
    assert len(said) == 1, cold.stderr  # once, though several functions compile
    assert said[0].startswith("track: compiling the kernels (first run only, ~")
    assert str(tmp_path / "numba") in said[0]  # where the cache goes
    assert "compiling" not in warm.stderr, warm.stderr
    # is_cold (tracker batch's check) reads the contour pass's cache: empty here
    assert cold.stdout.split() == ["tracked", "cold"]


def test_the_cache_falls_back_to_a_temporary_folder_when_the_package_and_home_are_read_only(tmp_path):
    blocker = tmp_path / "a file"
    blocker.write_text("")
    read_only = blocker / "cache"  # under a regular file: no one can create it, root included
    chosen = fallback_cache_dir({}, read_only, read_only)
    assert chosen is not None and chosen.parent == Path(os.environ.get("TMPDIR", "/tmp"))
    assert fallback_cache_dir({}, read_only, tmp_path / "user") is None  # numba's own fallback works
    assert fallback_cache_dir({"NUMBA_CACHE_DIR": "/x"}, read_only, read_only) is None  # the user's wins


# 2. next: lines --------------------------------------------------------------------------------


def test_next_lines_quote_paths_with_spaces(clean_take, tmp_path, capsys):
    take = tmp_path / "a take"
    assert main(["synth", "--motion", "walk", "--cameras", "2", "--size", "160x120", "--frames", "2",
                 "--out", str(take), "--quiet"]) == 0  # fmt: skip
    (argv,) = _next_argv(capsys.readouterr().out)
    assert argv == ["tracker", "track", str(take), "--init", str(take / "truth.trc"), "--out", "result/"]
    out = tmp_path / "my result"
    assert _track(clean_take, out, "--init", str(clean_take / "truth.trc"), "--frames", "2") == 0
    overlay, evaluate = _next_argv(capsys.readouterr().out)
    assert overlay == ["tracker", "overlay", str(out), "--frame", "0", "--sheet", "sheet.png"]
    assert evaluate == ["tracker", "eval", str(out), "--truth", str(clean_take / "truth.trc")]
    assert main(["eval", str(out), "--truth", str(clean_take / "truth.trc"), "--no-plots"]) == 0
    assert _next_argv(capsys.readouterr().out)[1] == ["tracker", "view", str(out), "--html", "viewer.html"]


# 3. resume messages and run.json ---------------------------------------------------------------


def test_resume_names_its_frame_and_records_the_options_in_run_json(clean_take, tmp_path, capsys):
    out = tmp_path / "r"
    init = ["--init", str(clean_take / "truth.trc")]
    assert _track(clean_take, out, *init, "--frames", "2", "--max-iter", "8") == 0
    before = json.loads((out / "run.json").read_text())
    capsys.readouterr()
    with pytest.warns(UserWarning, match="options that differ"):
        assert _track(clean_take, out, "--resume", "--max-iter", "9") == 0
    text = capsys.readouterr().out
    assert f"track: resuming at frame 2 of {FRAMES} (frames 0-1 kept from the interrupted run" in text
    assert "2 frames at " in text and f"after resuming at frame 2 ({FRAMES} in the result)" in text
    record = json.loads((out / "run.json").read_text())
    assert record["options"]["tracker"]["solver"]["max_iter"] == 9  # the options in force
    (resumed,) = record["resumed"]
    assert resumed["at_frame"] == 2 and resumed["options_before"] == before["options"]
    assert "tracker.solver.max_iter" in resumed["changed"] and "workers" not in resumed["changed"]
    assert record["rate"] == before["rate"] and record["silhouettes"] == before["silhouettes"]


def test_resume_of_a_finished_result_says_nothing_is_left_instead_of_0_fps(clean_take, tmp_path, capsys):
    out = tmp_path / "r"
    assert _track(clean_take, out, "--init", str(clean_take / "truth.trc")) == 0
    run_json = (out / "run.json").read_text()
    capsys.readouterr()
    assert _track(clean_take, out, "--resume") == 0
    text = capsys.readouterr().out
    assert f"track: nothing left to track: {FRAMES} frames already done" in text
    assert "0.0 fps" not in text and "resuming at" not in text
    assert (out / "run.json").read_text() == run_json  # nothing tracked: nothing to record


def test_resume_with_nothing_to_resume_runs_the_automatic_start(take, tmp_path, capsys, monkeypatch):
    import tracker.pipeline.track_take as track_take_module
    from tracker.ik.start import initial_pose_from_trc

    started = []

    def auto_start(take_dir, rig, body, options, n_frames, models=None):  # the start, without MediaPipe
        started.append(take_dir)
        return (*initial_pose_from_trc(body, take / "truth.trc"), None)

    monkeypatch.setattr(track_take_module, "segmenter_models", lambda *a: (None, None))
    monkeypatch.setattr(track_take_module, "_auto_start", auto_start)
    out = tmp_path / "never tracked"
    with pytest.warns(
        UserWarning, match=r"nothing to resume .*tracking from frame 0 with the automatic start"
    ):
        assert _track(take, out, "--resume", "--no-calibrate", "--frames", "2") == 0
    assert started == [take] and (out / "q.csv").read_text().count("\n") == 3  # header + 2 frames


# 4. error wording ------------------------------------------------------------------------------


def test_option_errors_name_the_flag_not_the_field(clean_take, tmp_path, capsys):
    assert _track(clean_take, tmp_path / "r", "--init", str(clean_take / "truth.trc"), "--rate", "-1") == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line == "tracker track: error: --rate must be a positive number of Hz, got -1.0"


def test_every_option_field_the_cli_sets_has_its_flag():
    """Each keyword ``_run_options`` gives an option class maps to a flag (nested option
    objects aside): so no OptionError of theirs reaches the user as ``RunOptions.<field>``."""
    import ast
    import inspect

    from tracker.cli import commands

    tree = ast.parse(inspect.getsource(commands._run_options))
    classes = {"SolverOptions", "TrackerOptions", "EvidenceOptions", "RunOptions"}
    nested = {"solver", "tracker", "evidence"}
    fields = {
        f"{call.func.id}.{kw.arg}"
        for call in ast.walk(tree)
        if isinstance(call, ast.Call) and isinstance(call.func, ast.Name) and call.func.id in classes
        for kw in call.keywords
        if kw.arg not in nested
    }
    assert len(fields) > 15
    assert sorted(fields - set(OPTION_FLAGS)) == []
    assert all(flag.startswith("--") for flag in OPTION_FLAGS.values())


@pytest.mark.parametrize("command", ["track", "calibrate"])
def test_init_and_init_q_together_are_refused(command, clean_take, tmp_path, capsys):
    argv = [command, str(clean_take), "--out", str(tmp_path / "r"), "--init", str(clean_take / "truth.trc"),
            "--init-q", str(clean_take / "truth_q.csv")]  # fmt: skip
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    assert "argument --init-q: not allowed with argument --init" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


@pytest.mark.skipif(find_spec("viz.overlay") is None or find_spec("cv2") is None, reason="extra viz")
def test_overlay_refuses_zero_samples(tmp_path, capsys):
    status = main(["overlay", str(tmp_path / "result"), "--sheet", str(tmp_path / "s.png"), "--samples", "0"])
    assert status == 2
    assert capsys.readouterr().err.strip() == (
        "tracker overlay: error: --samples must be an integer >= 1 (contour samples per generator line), got 0"
    )


def _trc_without(take: Path, path: Path, frame: int, keep: int) -> Path:
    """truth.trc with all but its first ``keep`` markers blank in ``frame``."""
    trc = read_trc(take / "truth.trc")
    points = np.array(trc.points)
    points[frame, keep:] = np.nan
    write_trc(path, list(trc.names), points, trc.rate)
    return path


@pytest.mark.parametrize(
    "frame, keep, expected",
    [(0, 0, "no pelvis.trc: frame 0 (Frame# 1): no position for the pelvis marker(s) RHip, LHip"),
     (2, 2, "no pelvis.trc: scaling the body to its markers: frame 2 (Frame# 3): 2 usable keypoint(s)")],
)  # fmt: skip
def test_an_ik_error_from_a_trc_names_the_file_and_the_frame(
    frame, keep, expected, clean_take, tmp_path, capsys
):
    bad = _trc_without(clean_take, tmp_path / "no pelvis.trc", frame, keep)
    assert _track(clean_take, tmp_path / "r", "--init", str(bad)) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("tracker track: error: ") and expected in line, line
    assert "fit_keypoints" not in line and "fit_sequence" not in line


# 5. a closed pipe ------------------------------------------------------------------------------


def test_a_reader_that_closes_the_pipe_ends_the_command_silently():
    """``tracker body | head -1``: our end of the pipe is closed before the command writes,
    the surest way to make its writes fail."""
    proc = subprocess.Popen([sys.executable, "-m", "tracker.cli", "body"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=_env())  # fmt: skip
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141  # as if killed by SIGPIPE, like git
    assert "Broken pipe" not in err and "BrokenPipeError" not in err and err == ""


# 6. tracker batch --init NAME ------------------------------------------------------------------


@pytest.fixture
def session(clean_take, tmp_path) -> Path:
    root = tmp_path / "session"
    for name in ("P01/walk", "P02/walk"):
        shutil.copytree(clean_take, root / name)  # truth.trc, no init.trc
    return root


def test_batch_init_names_the_start_trc_of_each_take(session, tmp_path, capsys):
    distributed = pytest.importorskip("distributed", reason='extra batch (pip install -e ".[batch]")')
    from tracker.pipeline.batch import read_batch_csv, run_batch

    out = tmp_path / "out"
    with (
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
        ) as c,
        distributed.Client(c) as client,
    ):
        report = run_batch(session, out, client=client, frames=2, progress=False, init="truth.trc")
    rows = read_batch_csv(report.csv_path)
    assert [(r["take"], r["status"], r["start"]) for r in rows] == [
        ("P01/walk", "done", "truth.trc"),
        ("P02/walk", "done", "truth.trc"),
    ]
    single = tmp_path / "single"  # the same start as tracker track --init truth.trc
    take = session / "P01" / "walk"
    assert _track(take, single, "--init", str(take / "truth.trc"), "--frames", "2") == 0
    assert (out / "P01" / "walk" / "q.csv").read_bytes() == (single / "q.csv").read_bytes()


def test_batch_says_per_take_which_lack_the_init_file(session, tmp_path):
    from tracker.pipeline.sessions import find_takes, start_lines

    (session / "P02" / "walk" / "truth.trc").unlink()
    jobs = find_takes(session, tmp_path / "out", "truth.trc")
    assert [(j.name, j.start) for j in jobs] == [("P01/walk", "truth.trc"), ("P02/walk", "auto")]
    rows = [{"take": j.name, "start": j.start, "attempts": 1} for j in jobs]
    assert start_lines(rows, "truth.trc") == [
        "batch: P02/walk: no truth.trc in its folder: the automatic start"
    ]
    assert start_lines(rows, None)[0].startswith("batch: the automatic start for 1 take(s) without init.trc")


def test_batch_init_must_be_a_name_inside_the_take(session, tmp_path, capsys):
    assert (
        main(["batch", str(session), "--out", str(tmp_path / "out"), "--init", "/elsewhere/truth.trc"]) == 2
    )
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("tracker batch: error: --init must be a file name looked up in each take folder")


def test_batch_cli_passes_init_to_the_batch(session, tmp_path, capsys, monkeypatch):
    import tracker.pipeline.batch as batch

    seen = {}

    def fake_run_batch(root, out, **kwargs):
        seen.update(kwargs)
        return batch.BatchReport((), Path(out) / "batch.csv", 0.0, 0)

    monkeypatch.setattr(batch, "run_batch", fake_run_batch)
    assert (
        main(["batch", str(session), "--out", str(tmp_path / "out"), "--init", "truth.trc", "--quiet"]) == 0
    )
    assert seen["init"] == "truth.trc"


# 7. docs and help ------------------------------------------------------------------------------


def _help(*argv) -> str:
    with pytest.raises(SystemExit):
        main([*argv, "--help"])


@pytest.mark.parametrize("argv", [[], ["export"]])
def test_help_lists_every_export_format_on_its_own_line(argv, capsys):
    from tracker.io.export import FORMATS

    _help(*argv)
    text = capsys.readouterr().out
    for fmt, default in FORMATS.items():
        (line,) = [ln for ln in text.splitlines() if ln.startswith(f"  {fmt} ")]
        assert default in line  # and the file it writes by default


def test_demo_refuses_a_folder_that_is_not_a_previous_demo(tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    assert main(["demo", "--out", str(mine), "--cameras", "2", "--size", "160x120", "--frames", "2"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "not empty and not a previous demo's folder (it holds notes.txt)" in line and "--force" in line
    assert (mine / "notes.txt").read_text() == "keep me" and sorted(os.listdir(mine)) == ["notes.txt"]


def test_demo_replaces_a_previous_demo_saying_so_and_force_keeps_other_files(tmp_path):
    out = tmp_path / "demo_out"
    for part in ("take", "result"):
        (out / part).mkdir(parents=True)
        (out / part / "stale.png").write_text("")
    line = prepare_demo_out(out, force=False)
    assert line == f"demo: replacing the previous demo's take/ and result/ in {out.resolve()}"
    assert os.listdir(out) == []
    (out / "take").mkdir()
    (out / "notes.txt").write_text("keep me")
    assert prepare_demo_out(out, force=True).startswith("demo: replacing the previous demo's take/")
    assert os.listdir(out) == ["notes.txt"]
    assert prepare_demo_out(tmp_path / "new", force=False) is None


def test_a_calibration_found_above_the_take_is_named(take, tmp_path, capsys):
    shared = take.parent / "calibration"
    shared.mkdir()
    (take / "calibration.toml").replace(shared / "calibration.toml")
    assert _track(take, tmp_path / "r", "--init", str(take / "truth.trc"), "--frames", "1") == 0
    text = capsys.readouterr().out
    assert f"track: calibration: {(shared / 'calibration.toml').resolve()} (shared, found above" in text


def test_the_own_calibration_is_not_announced(clean_take, tmp_path, capsys):
    assert _track(clean_take, tmp_path / "r", "--init", str(clean_take / "truth.trc"), "--frames", "1") == 0
    assert "calibration:" not in capsys.readouterr().out


def test_the_shared_clips_skip_reason_says_where_to_get_them():
    from conftest import NO_SHARED_MOTIONS, SHARED_MOTIONS

    assert str(SHARED_MOTIONS) in NO_SHARED_MOTIONS and "TRACKER_MOTIONS" in NO_SHARED_MOTIONS
    assert "DeepMimic" in NO_SHARED_MOTIONS and "tracker/data/README.md" in NO_SHARED_MOTIONS
    assert (REPO / "tracker" / "data" / "README.md").read_text().count("DeepMimic") >= 1


def test_the_readme_results_table_says_which_clips_ship():
    readme = (REPO / "README.md").read_text()
    results = readme[readme.index("## Results") : readme.index("## Layout")]
    rows = [
        ln.split("|")[1].strip() for ln in results.splitlines() if ln.startswith("| ") and "---" not in ln
    ]
    clips = [c for c in rows if c != "clip"]
    shipped = {p.stem for p in (REPO / "tracker" / "data").glob("*.trc")}
    assert shipped == {"walk", "kick"} and set(clips) > shipped
    note = results[results.index("| clip") :]
    for clip in sorted(set(clips) - shipped):
        assert clip in note
    assert "ship" in note and "tracker/data" in note and "DeepMimic" in note
