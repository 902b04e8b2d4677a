"""A real browser: headless chromium (software GL) loads a saved viewer page; the screenshot is
not blank and shows the body's colours. Skipped, with the reason, where chromium is absent."""

from __future__ import annotations

import shutil
import subprocess

import cv2
import numpy as np
import pytest

pytest.importorskip("meshcat", reason="meshcat is the viz extra: pip install 'tracker[viz]'")

from tracker.body import Body  # noqa: E402
from tracker.camera.rig import Rig  # noqa: E402
from tracker.synth.raycast import part_colours  # noqa: E402
from viz.viewer import Viewer  # noqa: E402

WINDOW = (800, 600)


def chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    pytest.skip("chromium not installed: apt-get install chromium (.ci/run installs it)")


def screenshot(browser: str, page, out, profile) -> np.ndarray:
    """Load ``page`` headless with software WebGL and return the screenshot, (H, W, 3) BGR."""
    args = [
        browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        f"--user-data-dir={profile}", "--use-gl=swiftshader", "--enable-unsafe-swiftshader",
        f"--window-size={WINDOW[0]},{WINDOW[1]}", "--virtual-time-budget=5000",
        f"--screenshot={out}", page.as_uri(),
    ]  # fmt: skip
    run = subprocess.run(args, capture_output=True, text=True, timeout=180)
    image = cv2.imread(str(out))
    assert image is not None, f"no screenshot (exit {run.returncode}): {run.stderr[-2000:]}"
    return image


def hue_mask(image_bgr: np.ndarray, rgb, tol_deg: float = 14.0, min_sat: float = 0.3) -> np.ndarray:
    """Pixels whose hue is within ``tol_deg`` of the colour ``rgb`` (0-1) and that are saturated:
    shading changes a surface's brightness, not its hue."""
    hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV_FULL).astype(float)
    target = cv2.cvtColor(np.uint8([[np.round(np.array(rgb)[::-1] * 255)]]), cv2.COLOR_BGR2HSV_FULL)[0, 0]
    dh = np.abs(hsv[..., 0] - float(target[0])) * 360 / 256
    dh = np.minimum(dh, 360 - dh)
    return (dh < tol_deg) & (hsv[..., 1] / 255 > min_sat) & (hsv[..., 2] > 25)


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    body = Body.from_urdf(None)
    out = tmp_path_factory.mktemp("page") / "viewer.html"
    with Viewer(body, Rig.ring(4, (160, 120))) as viewer:
        q = body.neutral()
        viewer.animate(np.stack([q, q]), fps=30, play=False)
        viewer.look_from([2.6, -1.2, 1.3], target_world=(0.0, 0.0, 0.9), fov_deg=45)
        viewer.save_html(out)
    return out, body


def test_saved_page_renders_the_body_in_headless_chromium(tmp_path, page):
    browser = chromium()
    path, body = page
    image = screenshot(browser, path, tmp_path / "shot.png", tmp_path / "profile")
    assert image.shape[:2] == (WINDOW[1], WINDOW[0])
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(float)
    assert grey.std() > 8.0, f"blank screenshot (grey std {grey.std():.2f})"
    colours = dict(zip([c.name for c in body.cones], part_colours(body), strict=True))
    found = {}
    for part in ("torso", "thigh_r", "upper_arm_r", "head"):
        found[part] = int(hue_mask(image, colours[part]).sum())
    # the body spans ~250 px in height: each of these parts covers hundreds of pixels
    assert all(n > 150 for n in found.values()), found
    # and the colours sit where the body is: in the middle of the page, not everywhere
    torso = hue_mask(image, colours["torso"])
    ys, xs = np.nonzero(torso)
    assert 0.25 * WINDOW[0] < xs.mean() < 0.75 * WINDOW[0] and ys.mean() < 0.75 * WINDOW[1]
