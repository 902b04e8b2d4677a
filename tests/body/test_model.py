"""The URDF file itself: loads cleanly, meshes agree with cones, bad files give typed errors."""

import importlib.util
import logging
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from tracker.body import Body, default_urdf_path
from tracker.body.urdf import _rpy_matrix, read_urdf
from tracker.errors import ModelError

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("make_meshes", ROOT / "model" / "make_meshes.py")
make_meshes = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_meshes)


def test_urdf_loads_in_pinocchio_without_warnings(capfd):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = pin.buildModelFromUrdf(str(default_urdf_path()), pin.JointModelFreeFlyer())
    out, err = capfd.readouterr()
    assert model.nq == 41 and model.nv == 40
    assert err == "" and out == ""


def test_urdf_loads_in_yourdfpy_without_warnings(caplog):
    import yourdfpy

    with caplog.at_level(logging.WARNING), warnings.catch_warnings():
        warnings.simplefilter("error")
        urdf = yourdfpy.URDF.load(str(default_urdf_path()))
    assert urdf.num_actuated_joints == 34
    assert len(urdf.scene.geometry) == 18
    assert [r for r in caplog.records if r.levelno >= logging.WARNING] == []


def test_visual_meshes_agree_with_cone_parameters():
    desc = read_urdf(default_urdf_path())
    text = default_urdf_path().read_text()
    for cone in desc.cones:
        tri, _ = make_meshes.read_stl(default_urdf_path().parent / "meshes" / f"{cone.link}.stl")
        v = tri.reshape(-1, 3).astype(float)
        s = cone.shape
        # float32 vertices: agreement to ~1e-6 m
        assert v[:, 2].min() == pytest.approx(s.z1, abs=1e-6)
        assert v[:, 2].max() == pytest.approx(s.z2, abs=1e-6)
        rim = np.abs(v[:, 0]) + np.abs(v[:, 1]) > 1e-9  # not a cap centre
        w = 1 + s.k * v[rim, 2]
        r = np.hypot(v[rim, 0] / (s.a * w), v[rim, 1] / (s.b * w))
        assert np.allclose(r, 1.0, atol=1e-5), cone.link
        # the visual is placed where the cone is
        block = re.search(rf'<link name="{cone.link}">(.*?)</link>', text, re.S).group(1)
        origin = re.search(r'<origin xyz="([^"]*)" rpy="([^"]*)"', block)
        assert np.allclose([float(x) for x in origin.group(1).split()], cone.xyz)
        assert np.allclose(_rpy_matrix([float(x) for x in origin.group(2).split()]), _rpy_matrix(cone.rpy))


def _edited(tmp_path, old, new, count=1):
    text = default_urdf_path().read_text()
    assert old in text
    path = tmp_path / "broken.urdf"
    path.write_text(text.replace(old, new, count))
    return path


def test_body_part_without_cone_raises_naming_the_link(tmp_path):
    text = default_urdf_path().read_text()
    cone_line = re.search(r"\s*<tracker:cone [^>]*/>", text[text.index('<link name="forearm_l">') :]).group(0)
    path = _edited(tmp_path, '<link name="forearm_l">' + cone_line, '<link name="forearm_l">')
    with pytest.raises(ModelError, match=r"broken\.urdf.*forearm_l.*cone"):
        Body.from_urdf(path)


def test_joint_without_limits_raises_naming_the_joint(tmp_path):
    text = default_urdf_path().read_text()
    block = text[text.index('<joint name="knee_l_flexion"') :]
    limit = re.search(r"\s*<limit [^>]*/>", block).group(0)
    path = tmp_path / "broken.urdf"
    i = text.index('<joint name="knee_l_flexion"')
    path.write_text(text[:i] + block.replace(limit, "", 1))
    with pytest.raises(ModelError, match=r"broken\.urdf.*knee_l_flexion.*limits"):
        Body.from_urdf(path)


def test_invalid_cone_field_raises_naming_link_and_field(tmp_path):
    path = _edited(tmp_path, 'a="0.085" b="0.08" k="-0.82"', 'a="-0.085" b="0.08" k="-0.82"')
    with pytest.raises(ModelError, match=r"thigh_r.*a=-0.085"):
        Body.from_urdf(path)
    path = _edited(tmp_path, 'a="0.085" b="0.08" k="-0.82"', 'a="0.085" b="fat" k="-0.82"')
    with pytest.raises(ModelError, match=r"thigh_r.*'b'"):
        Body.from_urdf(path)


def test_missing_file_and_bad_xml_raise_model_error(tmp_path):
    with pytest.raises(ModelError, match="nope.urdf"):
        Body.from_urdf(tmp_path / "nope.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot><link name='x'>")
    with pytest.raises(ModelError, match="bad.urdf.*XML"):
        Body.from_urdf(bad)


def test_plain_install_finds_the_default_model(tmp_path):
    """A non-editable install, imported from another working directory, ships model/."""
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
         "--target", str(target), str(ROOT)],
        check=True, capture_output=True, cwd=tmp_path,
    )  # fmt: skip
    code = (
        "import tracker.body as b; p = b.default_urdf_path(); "
        "assert 'site' in str(p), p; body = b.Body.from_urdf(); print(body.nv, p)"
    )
    env = {"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("40 ")
    assert (Path(out.stdout.split()[1]).parent / "meshes" / "thigh_r.stl").is_file()


def test_default_urdf_found_in_a_checkout_that_is_not_installed(monkeypatch):
    """Without the installed ``tracker.model_data`` the default body is the checkout's
    ``model/humanoid.urdf`` (run from a clone with ``PYTHONPATH`` and no ``pip install``)."""
    import importlib.resources as resources

    def missing(name):
        raise ModuleNotFoundError(name)

    monkeypatch.setattr(resources, "files", missing)
    path = default_urdf_path()
    assert path == ROOT / "model" / "humanoid.urdf" and path.is_file()
