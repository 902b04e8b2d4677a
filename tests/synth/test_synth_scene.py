"""The synthetic scene: static textured background, clutter, illumination drift, sensor noise,
floor shadow, options checks."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.synth.raycast import PosedCones
from tracker.synth.render import render
from tracker.synth.scene import Scene, SynthOptions


def test_background_is_deterministic_from_the_seed_and_differs_between_seeds(rig):
    a = Scene(rig, SynthOptions(seed=3, clutter=4))
    b = Scene(rig, SynthOptions(seed=3, clutter=4))
    c = Scene(rig, SynthOptions(seed=4, clutter=4))
    for j in range(len(rig)):
        np.testing.assert_array_equal(a.background(j), b.background(j))
        assert np.abs(a.background(j) - c.background(j)).mean() > 0.01


def test_background_is_textured_not_uniform(rig):
    bg = Scene(rig, SynthOptions()).background(0)
    assert bg.shape == (120, 160, 3) and bg.dtype == np.float32
    assert 0.0 <= bg.min() and bg.max() <= 1.0
    grey = bg.mean(axis=2)
    assert grey.std() > 0.03  # low-frequency variation
    assert np.abs(np.diff(grey, axis=1)).mean() > 0.003  # and texture at the pixel scale


def test_clutter_changes_the_background(rig):
    plain = Scene(rig, SynthOptions(seed=1)).background(1)
    cluttered = Scene(rig, SynthOptions(seed=1, clutter=8)).background(1)
    changed = np.abs(cluttered - plain).max(axis=2) > 0.05
    assert 0.02 < changed.mean() < 0.9


def test_empty_scene_frames_are_static_without_noise_and_drift(rig):
    scene = Scene(rig, SynthOptions(noise_sigma=0.0, illumination=0.0))
    f0, f7 = scene.compose(0, 0, None), scene.compose(0, 7, None)
    np.testing.assert_array_equal(f0, f7)
    np.testing.assert_array_equal(scene.background_frame(0, 0), f0)


def test_illumination_gain_drifts_smoothly_within_its_amplitude(rig):
    scene = Scene(rig, SynthOptions(illumination=0.2, seed=5))
    g = np.array([scene.gain(f) for f in range(-50, 400)])
    assert np.all(np.abs(g - 1) <= 0.2 + 1e-12)
    assert g.max() - g.min() > 0.1  # it does drift
    assert np.abs(np.diff(g)).max() < 0.02  # smoothly: at most 2 % per frame


def test_sensor_noise_has_the_requested_standard_deviation(rig):
    clean = Scene(rig, SynthOptions(noise_sigma=0.0)).compose(0, 3, None).astype(float)
    noisy = Scene(rig, SynthOptions(noise_sigma=4.0)).compose(0, 3, None).astype(float)
    inner = (clean > 20) & (clean < 235)  # away from clipping
    assert np.std((noisy - clean)[inner]) == pytest.approx(4.0, rel=0.05)
    again = Scene(rig, SynthOptions(noise_sigma=4.0)).compose(0, 3, None)
    np.testing.assert_array_equal(noisy, again)  # deterministic per (seed, camera, frame)
    other = Scene(rig, SynthOptions(noise_sigma=4.0)).compose(0, 4, None)
    assert np.any(other != again)


def test_composed_frame_shows_the_body_where_the_silhouette_is(body, rig):
    q = body.neutral()
    scene = Scene(rig, SynthOptions(noise_sigma=0.0))
    r = render(body, q, rig[0])
    frame = scene.compose(0, 0, r).astype(float)
    empty = scene.compose(0, 0, None).astype(float)
    assert frame.shape == (120, 160, 3)
    differs = np.abs(frame - empty).max(axis=2) > 0
    assert not differs[~r.mask].any()  # outside the silhouette: the background, untouched
    assert differs[r.mask].mean() > 0.9  # on it: the shaded body


def test_grey_frames_are_single_channel(rig):
    frame = Scene(rig, SynthOptions(colour=False)).compose(2, 0, None)
    assert frame.shape == (120, 160) and frame.dtype == np.uint8


def test_floor_shadow_darkens_only_the_floor_near_the_feet(body, rig):
    q = body.neutral()
    scene = Scene(rig, SynthOptions(shadow=0.6))
    shadow = scene.shadow(0, PosedCones.of(body, q))
    assert shadow.min() < 0.7 and shadow.max() == 1.0
    r = render(body, q, rig[0])
    rows = np.nonzero((shadow < 0.9).any(axis=1))[0]
    feet = np.nonzero(r.mask.any(axis=1))[0].max()
    assert rows.min() > feet - 25  # around and below the feet in the image, not up the wall
    assert Scene(rig, SynthOptions()).shadow(0, PosedCones.of(body, q)) is None


@pytest.mark.parametrize(
    "kwargs",
    [
        {"noise_sigma": -1.0},
        {"illumination": 1.5},
        {"clutter": -2},
        {"background_frames": 1.5},
        {"seed": -1},
        {"shadow": 2.0},
        {"supersample": 0},
    ],
)
def test_synth_options_raise_on_invalid_values(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        SynthOptions(**kwargs)
