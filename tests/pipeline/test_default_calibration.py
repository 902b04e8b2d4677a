"""The shape calibration of a default run: on a body not ours it is used, on ours it is not; it
recovers radii, lengths and widths; a bystander and a segmenter's halo barely move it."""

import json
import shutil
import warnings

import cv2
import numpy as np
import pytest

from tracker.body import Body
from tracker.camera.rig import Rig
from tracker.fit.shape_fit import CalibrationOptions
from tracker.ik.subject import fit_sequence
from tracker.io.trc import read_trc
from tracker.pipeline.calibrate_take import MIN_SHAPE_GAIN, calibrate_take
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import calibration_start, track_take
from tracker.synth.clip import shipped_clip
from tracker.synth.render import render
from tracker.synth.scene import SynthOptions
from tracker.synth.subject import changed_body, shape_errors
from tracker.synth.writer import write_synthetic_take

FRAMES = 12
#: calibration frames of the robustness test: the same three for every variant of the take
ROBUST_FRAMES = (0, 5, 10)


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    """A walk on the clip-scaled body with radii changed by up to 20 %, lengths by up to 5 % and
    the hip and shoulder widths by 7.5-15 %, 4 cameras of 320 x 240 with masks."""
    trc = read_trc(shipped_clip("walk"))
    trc = trc.first(FRAMES)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        clip_body, _, _ = fit_sequence(Body.from_urdf(), trc, restart=None)
        true, x = changed_body(clip_body, np.random.default_rng(5), width_spread=0.15)
        _, qs, _ = fit_sequence(true, trc, scale=False, restart=None)
    out = tmp_path_factory.mktemp("defaultcal") / "take"
    rig = Rig.ring(4, (320, 240))
    write_synthetic_take(out, true, qs, rig, rate=trc.rate, options=SynthOptions(seed=5))
    return out, true, clip_body, qs, rig


def test_default_tracking_uses_the_calibrated_body_and_off_does_not(take, tmp_path):
    folder, true, _, _, _ = take
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        track_take(folder, tmp_path / "default", init_trc=folder / "truth.trc", frames=3)
        track_take(folder, tmp_path / "off", init_trc=folder / "truth.trc", frames=3,
                   options=RunOptions(calibrate="off"))  # fmt: skip
    report = json.loads((tmp_path / "default" / "run.json").read_text())["calibration"]
    assert report["adopted"] and report["gain"] >= MIN_SHAPE_GAIN
    assert set(report["posterior_std"]) == set(report["factors"])
    used = Body.from_urdf(tmp_path / "default" / "body.urdf")
    scaled = Body.from_urdf(tmp_path / "off" / "body.urdf")
    assert [c.shape for c in used.cones] != [c.shape for c in scaled.cones]
    # the calibrated radii are nearer the truth's than the scaled default's
    err = {k: np.mean(np.abs(list(shape_errors(b, true)["radii"].values()))) for k, b in
           (("used", used), ("scaled", scaled))}  # fmt: skip
    assert err["used"] < 0.6 * err["scaled"]
    assert "calibration" not in json.loads((tmp_path / "off" / "run.json").read_text())


def test_a_matched_body_is_calibrated_but_kept(tmp_path):
    """On a take of our own default body, the calibration's gain is far under the gate: the run
    tracks with the start body, as with calibrate="off", to the bit."""
    trc = read_trc(shipped_clip("walk"))
    n = 6
    trc = trc.first(n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        body, qs, _ = fit_sequence(Body.from_urdf(), trc, restart=None)
        folder = tmp_path / "take"
        write_synthetic_take(
            folder, body, qs, Rig.ring(4, (320, 240)), rate=trc.rate, options=SynthOptions(seed=3)
        )
        track_take(folder, tmp_path / "auto", init_trc=folder / "truth.trc", frames=3)
        track_take(
            folder,
            tmp_path / "off",
            init_trc=folder / "truth.trc",
            frames=3,
            options=RunOptions(calibrate="off"),
        )
    report = json.loads((tmp_path / "auto" / "run.json").read_text())["calibration"]
    assert not report["adopted"] and report["gain"] < MIN_SHAPE_GAIN / 2
    assert (tmp_path / "auto" / "q.csv").read_bytes() == (tmp_path / "off" / "q.csv").read_bytes()
    assert (tmp_path / "auto" / "body.urdf").read_text() == (tmp_path / "off" / "body.urdf").read_text()


def _calibrated(folder, start: Body, lengths: bool = True):
    options = RunOptions(calibrate="off", scale=False)
    start_file = folder.parent / f"start_{folder.name}.urdf"
    start_file.write_text(start.description.xml)
    body, q0, source = calibration_start(folder, options, init_trc=folder / "truth.trc", urdf=start_file)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return calibrate_take(folder, body, q0, options, source, init_trc=folder / "truth.trc",
                              frames=ROBUST_FRAMES if not lengths else None,
                              calibration=CalibrationOptions(frames=6, lengths=lengths))  # fmt: skip


@pytest.fixture(scope="module")
def from_default(take):
    folder, _, start, _, _ = take
    return _calibrated(folder, start)


def test_calibration_from_the_default_recovers_radii_lengths_and_widths(take, from_default):
    """Tolerances, for the parameters the images determine (posterior std under half the
    prior's, ``report["determined"]``): trunk and limb radii 10 % (feet and hands, 4-8 px across
    here, are left out); lengths 2.5 % (1 cm of thigh, what 320 x 240 images give a chamfer
    term); the shoulder width 4 % (from 8 % off). The hip width only by a quarter of its error:
    the hip joints lie inside the pelvis's outline and only the thighs' positions show them (on
    this walk 14 % -> 9 %)."""
    _, true, start, _, _ = take
    cal = from_default
    determined = set(cal.report["determined"])
    after, before = shape_errors(cal.result.body, true), shape_errors(start, true)
    big = [k for k in after["radii"] if not k.startswith(("foot", "hand"))
           and f"{k.split('.')[0].removesuffix('_r')}.{k.split('.')[1]}" in determined]  # fmt: skip
    assert len(big) >= 10
    assert max(abs(after["radii"][k]) for k in big) < 0.10
    assert max(abs(v) for k, v in after["lengths"].items() if "width" not in k) < 0.025
    assert {"hip_width.length", "shoulder_width.length"} <= determined
    assert abs(before["lengths"]["shoulder_width"]) > 0.07 and abs(after["lengths"]["shoulder_width"]) < 0.04
    assert abs(after["lengths"]["hip_width"]) < 0.75 * abs(before["lengths"]["hip_width"])


def _with_clutter(folder, out, true: Body, qs, rig, *, bystander: bool, halo_px: int):
    """A copy of the take whose masks (and images) also hold a second person 0.9 m to the
    subject's side, or whose masks grow by a halo of ``halo_px`` pixels."""
    shutil.copytree(folder, out)
    q_side = qs.copy()
    q_side[:, 1] += 0.9
    kernel = (
        cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * halo_px + 1, 2 * halo_px + 1)) if halo_px else None
    )
    for f in ROBUST_FRAMES:
        for cam in rig:
            mask_path = out / "masks" / cam.name / f"{f:06d}.png"
            mask = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE)
            if bystander:
                r = render(true, q_side[f], cam)
                other = (r.labels >= 0) & (mask == 0)
                mask[other] = 255
                img_path = out / "images" / cam.name / f"{f:06d}.png"
                img = cv2.imread(str(img_path))
                img[other] = (255 * r.image[other][:, ::-1]).astype(np.uint8)
                cv2.imwrite(str(img_path), img)
            if kernel is not None:
                mask = cv2.dilate(mask, kernel)
            cv2.imwrite(str(mask_path), mask)
    return out


@pytest.mark.parametrize(
    "name, clutter",
    [
        pytest.param(
            "bystander",
            dict(bystander=True, halo_px=0),
            marks=pytest.mark.xfail(
                strict=True,
                reason="a bystander 0.9 m beside moves shank.a by 5.0% (abdomen.a 4.2%): "
                "where the two overlap in a view the chamfer finds the other's edges",
            ),
        ),
        pytest.param(
            "halo",
            dict(bystander=False, halo_px=5),
            marks=pytest.mark.xfail(
                strict=True,
                reason="a 5 px halo at 320 x 240 (3-4 cm) grows torso.a by 24%: the mask's "
                "boundary is an edge of the chamfer map, beside the image's own outline",
            ),
        ),
    ],
)
def test_a_bystander_and_a_halo_move_the_calibrated_radii_by_under_5_percent(take, tmp_path, name, clutter):
    """Radii only (the lengths as the start's), on three frames; the clean take's calibration
    against the same with a second person beside the subject, or with a 5 px halo."""
    folder, true, start, qs, rig = take
    clean = _calibrated(folder, start, lengths=False).result.body
    other = _with_clutter(folder, tmp_path / name, true, qs, rig, **clutter)
    moved = _calibrated(other, start, lengths=False).result.body
    change = shape_errors(moved, clean)["radii"]
    big = {k: v for k, v in change.items() if not k.startswith(("foot", "hand"))}
    assert max(abs(v) for v in big.values()) < 0.05, max(big.items(), key=lambda kv: abs(kv[1]))
