"""The first hour of a new user (issue 13): the README's commands run as written, bad values
end in one line naming the option, and every command says what it did and what comes next.

One test (or one parametrised test) per item of the issue, in its order. Takes are tiny
(160x120, 4 cameras, 3 frames) except for item 9, which needs the 320x240 walk of the issue.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tracker.cli import main
from tracker.cli.parser import build_parser
from tracker.io.trc import read_trc, write_trc
from tracker.synth.clip import shipped_clip, synthesise_take

SIZE = (160, 120)
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def clean_take(tmp_path_factory):
    out = tmp_path_factory.mktemp("take")
    synthesise_take(shipped_clip("walk"), out, cameras=4, size=SIZE, frames=3, seed=2)
    return out


@pytest.fixture
def take(clean_take, tmp_path):
    return shutil.copytree(clean_take, tmp_path / "take")


@pytest.fixture(scope="module")
def clean_result(clean_take, tmp_path_factory):
    out = tmp_path_factory.mktemp("result") / "result"
    assert (
        main(
            ["track", str(clean_take), "--init", str(clean_take / "truth.trc"), "--out", str(out), "--quiet"]
        )
        == 0
    )
    return out


def _cli(*args: str) -> subprocess.CompletedProcess:
    """``tracker ARGS`` in a fresh process: what a user sees of warnings on stderr (in-process,
    pytest records warnings before they are printed)."""
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run([sys.executable, "-m", "tracker.cli", *map(str, args)], capture_output=True,
                          text=True, env=env, timeout=300)  # fmt: skip


def _one_error_line(err: str, command: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err  # one line, no traceback
    assert lines[0].startswith(f"tracker {command}: error: ")
    assert "Traceback" not in err
    return lines[0]


# 1 ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("motion", ["walk.trc", "walk"])
def test_synth_takes_the_readme_example_and_a_shipped_clip_name(motion, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # no walk.trc here: the shipped clip is meant
    args = ["synth", "--motion", motion, "--cameras", "2", "--size", "160x120", "--frames", "2",
            "--out", "take/", "--quiet"]  # fmt: skip
    assert main(args) == 0
    assert (tmp_path / "take" / "take.json").is_file()
    assert "next: tracker track" in capsys.readouterr().out


def test_synth_with_an_unknown_motion_lists_the_shipped_clips(tmp_path, capsys):
    assert main(["synth", "--motion", "sprint.trc", "--out", str(tmp_path / "t")]) == 2
    line = _one_error_line(capsys.readouterr().err, "synth")
    assert "sprint.trc" in line and "walk" in line and "kick" in line


# 2 ---------------------------------------------------------------------------------------------
def test_eval_without_matplotlib_prints_the_metrics_and_one_hint(
    clean_take, clean_result, monkeypatch, capsys
):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    for name in [m for m in sys.modules if m.startswith("matplotlib.") or m == "viz.plots"]:
        monkeypatch.delitem(sys.modules, name)
    assert main(["eval", str(clean_result), "--truth", str(clean_take / "truth.trc")]) == 0
    out, err = capsys.readouterr()
    assert "MPJPE" in out
    assert err.strip().count("\n") == 0 and 'pip install -e ".[viz]"' in err


# 3 ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "option, value",
    [("--max-iter", "0"), ("--max-iter", "-3"), ("--loss-scale", "-1"), ("--prior", "-1"),
     ("--frames", "0"), ("--samples", "0"), ("--workers", "0"), ("--loss-scale", "nan")],
)  # fmt: skip
def test_track_bad_values_are_one_line_naming_the_option(option, value, clean_take, tmp_path, capsys):
    args = ["track", str(clean_take), "--init", str(clean_take / "truth.trc"), "--out", str(tmp_path / "r"),
            "--quiet", option, value]  # fmt: skip
    assert main(args) == 2
    line = _one_error_line(capsys.readouterr().err, "track")
    assert f"{option} must be" in line
    assert not (tmp_path / "r" / "q.csv").exists()


@pytest.mark.parametrize("option, value", [("--cameras", "0"), ("--loop", "0"), ("--noise", "-1"),
                                           ("--clutter", "-2"), ("--frames", "0")])  # fmt: skip
def test_synth_bad_values_are_one_line_naming_the_option(option, value, tmp_path, capsys):
    assert main(["synth", "--motion", "walk", "--out", str(tmp_path / "t"), option, value]) == 2
    assert f"{option} must be" in _one_error_line(capsys.readouterr().err, "synth")


def test_demo_and_track_refuse_a_single_camera(clean_take, tmp_path, capsys):
    assert main(["demo", "--cameras", "1", "--out", str(tmp_path / "d")]) == 2
    assert "--cameras must be an integer >= 2" in _one_error_line(capsys.readouterr().err, "demo")
    take = shutil.copytree(clean_take, tmp_path / "take")
    from tracker.camera.rig import Rig

    Rig(Rig.load(take / "calibration.toml").cameras[:1]).save(take / "calibration.toml")
    for name in ("cam1", "cam2", "cam3"):  # no frames of cameras the calibration lacks
        shutil.rmtree(take / "images" / name)
    (take / "take.json").unlink()  # it lists the four cameras
    args = ["track", str(take), "--init", str(take / "truth.trc"), "--out", str(tmp_path / "r"), "--quiet"]
    assert main(args) == 2
    assert "at least two cameras" in _one_error_line(capsys.readouterr().err, "track")


# 4 ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("command", ["track", "demo"])
def test_cli_defaults_are_the_option_classes_defaults(command):
    from tracker.cli.commands import _run_options
    from tracker.pipeline.options import RunOptions

    argv = ["track", "take", "--init", "x.trc", "--out", "r"] if command == "track" else ["demo"]
    options = _run_options(build_parser().parse_args(argv))
    if command == "demo":  # the demo's one deliberate choice: background subtraction
        assert options.use_masks is False
        options = RunOptions(**{**options.__dict__, "use_masks": True})
    assert options == RunOptions()


# 5 ---------------------------------------------------------------------------------------------
def test_a_dropped_frame_warns_in_one_line_and_the_summary_counts_it_as_a_note(take):
    (take / "images" / "cam1" / "000001.png").unlink()
    out = take.parent / "result"
    captured = _cli("track", take, "--init", take / "truth.trc", "--out", out, "--quiet", "--workers", "1")
    assert captured.returncode == 0, captured.stderr
    warning = [ln for ln in captured.stderr.splitlines() if "cam1" in ln]
    assert warning and warning[0].startswith("warning: camera 'cam1': frame 1 unreadable")
    assert "UserWarning" not in captured.stderr and ".py:" not in captured.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert "dropped:cam1" in summary["flags"] and summary["flag_counts"]["dropped:cam1"] == 1
    rows = (out / "frames.csv").read_text().splitlines()[1:]
    failed = sum(1 for r in rows if r.split(",")[10] == "1")
    assert summary["flagged_frames"] == failed  # failure flags only; notes are not failures
    assert "notes (not failures), in frames: dropped:cam1 1" in captured.stdout
    docs = (REPO / "docs" / "formats.md").read_text()
    assert "flagged_frames" in docs and "notes" in docs


# 6 ---------------------------------------------------------------------------------------------
def test_an_empty_camera_folder_is_left_out_with_a_warning_naming_it(take):
    shutil.rmtree(take / "images" / "cam3")
    (take / "images" / "cam3").mkdir()
    out = take.parent / "result"
    captured = _cli("track", take, "--init", take / "truth.trc", "--out", out, "--quiet", "--workers", "1")
    assert captured.returncode == 0, captured.stderr
    err = captured.stderr
    assert "warning:" in err and "cam3" in err and "left out" in err
    assert json.loads((out / "summary.json").read_text())["cameras"] == ["cam0", "cam1", "cam2"]


def test_empty_camera_folders_leaving_one_camera_are_an_error(take, capsys):
    for name in ("cam1", "cam2", "cam3"):
        shutil.rmtree(take / "images" / name)
        (take / "images" / name).mkdir()
    args = ["track", str(take), "--init", str(take / "truth.trc"), "--out", str(take.parent / "r"), "--quiet"]
    assert main(args) == 2
    assert "at least two" in _one_error_line(capsys.readouterr().err, "track")


# 7 ---------------------------------------------------------------------------------------------
def test_a_missing_take_folder_says_it_does_not_exist(clean_take, tmp_path, capsys):
    args = [
        "track",
        str(tmp_path / "nope"),
        "--init",
        str(clean_take / "truth.trc"),
        "--out",
        str(tmp_path / "r"),
    ]
    assert main(args) == 2
    line = _one_error_line(capsys.readouterr().err, "track")
    assert "no such take folder" in line and "calibration.toml" not in line


# 8 ---------------------------------------------------------------------------------------------
def test_eval_names_the_truth_markers_it_could_not_match(clean_take, clean_result, tmp_path):
    trc = read_trc(clean_take / "truth.trc")
    names = ["LWristX" if n == "LWrist" else n for n in trc.names]
    write_trc(tmp_path / "renamed.trc", names, trc.points, trc.rate)
    captured = _cli("eval", clean_result, "--truth", tmp_path / "renamed.trc", "--no-plots")
    assert captured.returncode == 0, captured.stderr
    err = captured.stderr
    assert "warning:" in err and "LWrist" in err and "LWristX" in err and "left out" in err


# 9 ---------------------------------------------------------------------------------------------
def _synth_and_track(tmp_path, capsys, *synth_args) -> tuple[np.ndarray, list[bool]]:
    """The issue's run: ``synth --motion walk --size 320x240 --frames 30`` (plus
    ``synth_args``), then track from the truth and eval. Per frame, the largest keypoint error
    (mm) and whether the frame was flagged or a limb re-found there."""
    take, out = tmp_path / "take", tmp_path / "result"
    synth = ["synth", "--motion", "walk", "--size", "320x240", "--frames", "30", "--out", str(take), "--quiet"]
    assert main([*synth, *synth_args]) == 0
    assert main(["track", str(take), "--init", str(take / "truth.trc"), "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["eval", str(out), "--truth", str(take / "truth.trc"), "--no-plots"]) == 0
    assert "lost frames" in capsys.readouterr().out

    from tracker.io.results import read_results

    res, truth = read_results(out), read_trc(take / "truth.trc")
    idx = [truth.names.index(n) for n in res.keypoint_names]
    err_mm = 1e3 * np.linalg.norm(res.keypoints - truth.points[res.frames][:, idx], axis=2).max(axis=1)
    caught = [r["failed"] == "1" or "refound:" in r["flags"] for r in res.diagnostics]
    return err_mm, caught


def test_the_issues_320x240_walk_loses_no_limb_and_eval_counts_lost_frames(tmp_path, capsys):
    """The issue's run lost the left wrist from frame 20 on with the body before its
    placements (docs/results.md, "Where the joints sit in the flesh"); it loses nothing now:
    no keypoint is 30 mm off in any frame."""
    err_mm, _ = _synth_and_track(tmp_path, capsys)
    assert err_mm.max() < 30.0, err_mm.round(1)


@pytest.mark.xfail(
    strict=True,
    reason="in 4 views of 320x240 the right shoulder drifts 30-60 mm high in frames 9-18 (a "
    "clavicle elevation the silhouettes allow) and no flag says so; the same with the body "
    "before its placements, which also lost the left wrist at frames 26-29 (flagged)",
)
def test_every_frame_with_a_keypoint_30_mm_off_is_flagged_in_4_views(tmp_path, capsys):
    err_mm, caught = _synth_and_track(tmp_path, capsys, "--cameras", "4")
    off = np.flatnonzero(err_mm > 30.0)
    assert len(off) > 0  # a loss or a drift happens in this run
    assert all(caught[i] for i in off), (off, caught)


# 10 --------------------------------------------------------------------------------------------
def test_track_prints_a_short_report_and_the_json_on_request(clean_take, tmp_path, capsys):
    base = ["track", str(clean_take), "--init", str(clean_take / "truth.trc"), "--quiet"]
    assert main([*base, "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("track: ") and "next: " in out and "{" not in out
    assert main([*base, "--out", str(tmp_path / "b"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["frames"] == 3


def test_demo_explains_its_figures_says_where_it_writes_and_what_next(tmp_path, capsys):
    out = tmp_path / "demo"
    argv = ["demo", "--cameras", "3", "--size", "160x120", "--frames", "2", "--out", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert f"into {out.resolve()}" in text
    for term in ("MPJPE: ", "RMS chamfer: ", "silhouettes: "):
        assert term in text
    assert "next: tracker overlay" in text and "MB" in text


# 11 --------------------------------------------------------------------------------------------
def test_version_is_printed(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == "tracker 0.1.0"


@pytest.mark.parametrize(
    "command, option",
    [("demo", "--cameras"), ("demo", "--size"), ("demo", "--quiet"), ("synth", "--seed"),
     ("synth", "--quiet"), ("export", "--format")],
)  # fmt: skip
def test_every_option_has_a_help_text(command, option):
    sub = next(a for a in build_parser()._actions if a.dest == "command").choices[command]
    action = next(a for a in sub._actions if option in a.option_strings)
    assert action.help and len(action.help) > 5


def test_demo_quiet_prints_only_the_evaluation(tmp_path, capsys):
    argv = ["demo", "--cameras", "3", "--size", "160x120", "--frames", "2", "--out", str(tmp_path), "--quiet"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith("frames compared") and "demo:" not in captured.out
    assert "\r" not in captured.err


def test_synth_draws_no_progress_bar_into_a_pipe(tmp_path, capsys):
    assert main(["synth", "--motion", "walk", "--cameras", "2", "--size", "160x120", "--frames", "2",
                 "--out", str(tmp_path / "t")]) == 0  # fmt: skip
    assert capsys.readouterr().err == ""  # stderr is not a terminal here


def test_track_refuses_to_overwrite_a_result_without_resume_or_force(clean_take, clean_result, capsys):
    before = (clean_result / "q.csv").read_text()
    args = [
        "track",
        str(clean_take),
        "--init",
        str(clean_take / "truth.trc"),
        "--out",
        str(clean_result),
        "--quiet",
    ]
    assert main(args) == 2
    line = _one_error_line(capsys.readouterr().err, "track")
    assert "--resume" in line and "--force" in line
    assert (clean_result / "q.csv").read_text() == before
    assert main([*args, "--force"]) == 0


def test_readme_lists_every_result_file(clean_result):
    readme = (REPO / "README.md").read_text()
    block = readme[readme.index("A result folder gets") :][:400]
    for path in clean_result.iterdir():
        if path.is_file() and path.suffix != ".png":
            assert f"`{path.name}`" in block, path.name


# 12 --------------------------------------------------------------------------------------------
def test_bench_defaults_to_the_shipped_clips_on_a_fresh_clone(monkeypatch, tmp_path):
    monkeypatch.syspath_prepend(str(REPO / "bench"))
    import bench_tracking

    monkeypatch.setattr(bench_tracking, "SHARED", tmp_path / "absent")
    clips = bench_tracking.default_clips()
    assert clips == ["kick", "walk"]
    assert all(bench_tracking.clip_path(c).is_file() for c in clips)


def test_readme_using_it_on_a_take_block_runs_literally(tmp_path, monkeypatch, capsys):
    """The README's "Using it on a take" block, line by line, as written, in an empty folder.
    The viewer and overlay lines need the "viz" extra: without it they must fail in one line
    that names it (the fresh install without extras); with it they must succeed."""
    import importlib.util
    import shlex

    readme = (REPO / "README.md").read_text()
    section = readme[readme.index("## Using it on a take") :]
    block = section[
        section.index("```bash") + len("```bash") : section.index("```", section.index("```bash") + 7)
    ]
    lines = [ln.split("#")[0].strip() for ln in block.strip().splitlines()]
    lines = [ln for ln in lines if ln]
    assert len(lines) >= 6 and all(ln.startswith("tracker ") for ln in lines)
    monkeypatch.chdir(tmp_path)
    has_viz = all(importlib.util.find_spec(m) is not None for m in ("meshcat", "matplotlib"))
    for line in lines:
        args = shlex.split(line)[1:]
        status = main(args)
        err = capsys.readouterr().err
        if args[0] in ("view", "overlay") and not has_viz:
            assert status == 2 and "viz" in err and err.count("\n") == 1, (line, err)
        else:
            assert status == 0, (line, err)
    assert (tmp_path / "motion.bvh").is_file() and (tmp_path / "result" / "q.csv").is_file()
