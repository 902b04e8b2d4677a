"""The calibrated rig as a meshcat page (``tracker cameras extrinsics --html``): its cameras and
its boards are in the page's embedded commands."""

from __future__ import annotations

import base64
import re

import numpy as np
import pytest

pytest.importorskip("meshcat", reason="meshcat is the viz extra: pip install 'tracker[viz]'")
umsgpack = pytest.importorskip("umsgpack")

from tracker.camera.rig import Rig  # noqa: E402
from viz.rig_view import save_rig_html  # noqa: E402


def _commands(html: str) -> list[dict]:
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


@pytest.mark.parametrize("up_is_z", [True, False])
def test_the_page_holds_the_cameras_and_the_boards(tmp_path, up_is_z):
    rig = Rig.ring(3, (160, 120))
    board = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.7, 0.0], [0.0, 0.7, 0.0]])
    path = save_rig_html(rig, [board, board + [0.0, 0.0, 1.0]], tmp_path / "rig.html", up_is_z=up_is_z)
    commands = _commands(path.read_text(encoding="utf-8"))
    objects = {c["path"] for c in commands if c["type"] == "set_object"}
    assert {f"/meshcat/tracker/cameras/{n}/frustum" for n in rig.names} <= objects
    assert {"/meshcat/tracker/boards/0", "/meshcat/tracker/boards/1"} <= objects
    hidden = [c for c in commands if c["type"] == "set_property" and c["path"] == "/meshcat/tracker/body"]
    assert bool(hidden) == (not up_is_z)  # a first-camera world (y down) shows no body standing on Z


def test_extrinsics_html_writes_the_page_from_the_calibration_and_report(tmp_path, monkeypatch, capsys):
    import tracker.pipeline.camera_calibration as cc
    from tracker.cli.main import main

    rig = Rig.ring(3, (160, 120))
    board = [[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.7, 0.0], [0.0, 0.7, 0.0]]]

    def fake_run_extrinsics(folder, board_, out, **kwargs):  # the calibration itself is tested elsewhere
        rig.save(out)
        return {"board_outlines_m": board, "up": "z"}

    monkeypatch.setattr(cc, "run_extrinsics", fake_run_extrinsics)
    argv = ["cameras", "extrinsics", str(tmp_path), "--checkerboard", "4x7", "--square", "0.06",
            "--out", str(tmp_path / "c.toml"), "--html", str(tmp_path / "rig.html")]  # fmt: skip
    assert main(argv) == 0
    assert "wrote" in capsys.readouterr().out
    objects = {
        c["path"]
        for c in _commands((tmp_path / "rig.html").read_text(encoding="utf-8"))
        if c["type"] == "set_object"
    }
    assert "/meshcat/tracker/boards/0" in objects
