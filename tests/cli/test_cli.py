"""The command line: the demo end to end (small), and one-line errors on bad input."""

import subprocess
import sys

import pytest

from tracker.cli import main


def test_body_prints_the_model_summary(capsys):
    assert main(["body"]) == 0
    out = capsys.readouterr().out
    assert "nq = 41, nv = 40" in out and "thigh_r" in out


def test_demo_synthesises_tracks_and_evaluates(tmp_path, capsys):
    status = main(["demo", "--frames", "3", "--size", "240x180", "--out", str(tmp_path), "--quiet"])
    out = capsys.readouterr().out
    assert status == 0
    assert "MPJPE" in out and "RMS chamfer" in out and "fps" in out
    mpjpe = float(out.split("MPJPE")[1].split("mm")[0])
    assert mpjpe < 25  # tiny images (a pixel is ~1 cm): loose, but a failure would be far worse
    assert (tmp_path / "result" / "q.csv").is_file()
    assert (tmp_path / "take" / "truth.trc").is_file()


def test_track_without_an_initial_pose_or_segmenter_is_a_one_line_error(tmp_path, capsys, monkeypatch):
    """No --init: the automatic start needs the segmenter; without the extra, one line saying
    both ways out."""
    from tracker.body import Body
    from tracker.camera.rig import Rig
    from tracker.evidence import segmenter
    from tracker.synth import write_synthetic_take

    body = Body.from_urdf()
    write_synthetic_take(tmp_path / "take", body, body.neutral()[None], Rig.ring(2, (80, 60)), rate=30)
    monkeypatch.setattr(segmenter, "available", lambda: False)
    status = main(["track", str(tmp_path / "take"), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1 and "--init" in err and 'pip install -e ".[video]"' in err


def test_track_on_a_folder_without_calibration_names_the_file(tmp_path, capsys):
    trc = tmp_path / "init.trc"
    trc.write_text("")
    status = main(["track", str(tmp_path), "--init", str(trc), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert status == 2 and "calibration.toml" in err


def test_bad_size_argument_is_rejected_by_the_parser(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["synth", "--motion", "x.trc", "--out", "o", "--size", "640by480"])
    assert exc.value.code == 2
    assert "640x480" in capsys.readouterr().err


def test_the_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "tracker.cli", "body"], capture_output=True, text=True)
    assert out.returncode == 0 and "cones = 18" in out.stdout


def test_export_writes_bvh_and_mot_from_a_result(tmp_path, capsys):
    assert main(["demo", "--frames", "2", "--size", "200x150", "--out", str(tmp_path), "--quiet"]) == 0
    result = tmp_path / "result"
    for fmt in ("bvh", "mot"):
        out = tmp_path / f"motion.{fmt}"
        assert main(["export", str(result), "--format", fmt, "--out", str(out)]) == 0
        text = out.read_text()
        assert ("HIERARCHY" in text and "Frames: 2" in text) if fmt == "bvh" else ("endheader" in text)
    for fmt, name in (("osim", "body.osim"), ("trc", "markers.trc"), ("c3d", "markers.c3d")):
        assert main(["export", str(result), "--format", fmt]) == 0 and (result / name).is_file()
    capsys.readouterr()
    assert main(["export", str(tmp_path / "nothing"), "--format", "bvh"]) == 2


def test_track_options_switch_off_the_limb_search_and_the_signed_map():
    from tracker.cli.commands import _run_options
    from tracker.cli.parser import build_parser

    args = build_parser().parse_args(["track", "take", "--init", "i.trc", "--out", "r"])
    default = _run_options(args)
    assert default.tracker.limbs is not None and default.evidence.subpixel
    args = build_parser().parse_args(
        ["track", "take", "--init", "i.trc", "--out", "r", "--no-limb-search", "--paper-chamfer"]
    )
    off = _run_options(args)
    assert off.tracker.limbs is None and not off.evidence.subpixel


def test_track_fast_distances_and_look_ahead_in_a_process_run_and_are_recorded(tmp_path):
    """``--fast-distances`` and ``--look-ahead process`` (README, docs/conventions.md): a short
    take tracked end to end with both, recorded in run.json; the parser's defaults: exact distances, look-ahead auto."""
    import json

    from tracker.cli.commands import _run_options
    from tracker.cli.parser import build_parser
    from tracker.synth.clip import synthesise_take

    args = build_parser().parse_args(["track", "take", "--init", "i.trc", "--out", "r"])
    default = _run_options(args)
    assert default.evidence.exact_distances and default.look_ahead is None and not default.evidence_process
    off = _run_options(build_parser().parse_args(["track", "take", "--init", "i.trc", "--out", "r",
                                                  "--look-ahead", "off"]))  # fmt: skip
    assert off.look_ahead is False and not off.evidence_process
    take = tmp_path / "walk"
    synthesise_take("walk", take, cameras=2, size=(160, 120), frames=3, seed=2)
    out = tmp_path / "result"
    argv = ["track", str(take), "--init", str(take / "truth.trc"), "--out", str(out), "--quiet",
            "--ignore-masks", "--fast-distances", "--look-ahead", "process"]  # fmt: skip
    assert main(argv) == 0
    options = json.loads((out / "run.json").read_text())["options"]
    assert options["evidence"]["exact_distances"] is False and options["evidence_process"] is True
    assert (out / "q.csv").read_text().count("\n") == 4  # header and 3 frames
