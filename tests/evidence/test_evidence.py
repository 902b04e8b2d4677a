"""Silhouettes, edges and chamfer maps on a synthetic view with known geometry.

The scene (320 x 240, BGR): a textured background, a blue ellipse (the "person", antialiased by
4 x 4 supersampling) crossed by a dark inner line, and a soft shadow (blurred, down to half the
brightness) cast beside it; Gaussian noise of 3 grey levels per channel on every frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from tracker.errors import EvidenceError
from tracker.evidence import (
    EdgeOptions,
    EvidenceBuilder,
    EvidenceOptions,
    GaussianBackground,
    OpenCVBackground,
    Roi,
    SilhouetteOptions,
    build_evidence,
    clean_mask,
    compute_chamfer,
    silhouette_boundary,
    temporal_median,
)
from tracker.evidence.chamfer import INNER_EDGE_DEPTH, signed_chamfer_from_crops
from tracker.evidence.sampling import sample_map

WIDTH, HEIGHT = 320, 240
NOISE = 3.0  # grey levels per channel
ELLIPSE = (160.3, 120.7, 70.0, 45.0, np.deg2rad(20.0))  # centre x, y, semi-axes a, b, angle
LINE = (np.array([130.2, 105.4]), np.array([195.7, 140.1]))  # inner line end points, px
LINE_HALF_WIDTH = 1.0  # px
PERSON_BGR = np.array([200.0, 90.0, 50.0])
LINE_BGR = np.array([90.0, 40.0, 25.0])


@dataclass(frozen=True)
class Scene:
    background: np.ndarray  # (H, W, 3) float, the empty scene without noise
    empty_frames: list  # noisy frames of the empty scene, uint8
    frame: np.ndarray  # the person, the shadow and noise, uint8
    person: np.ndarray  # (H, W) bool, pixel centres inside the ellipse
    shadow_only: np.ndarray  # (H, W) bool, visibly shadowed and > 2 px from the person


def ellipse_inside(x, y, cx=ELLIPSE[0], cy=ELLIPSE[1], a=ELLIPSE[2], b=ELLIPSE[3]):
    c, s = np.cos(ELLIPSE[4]), np.sin(ELLIPSE[4])
    u = (x - cx) * c + (y - cy) * s
    v = -(x - cx) * s + (y - cy) * c
    return (u / a) ** 2 + (v / b) ** 2 <= 1.0


def line_distance(x, y):
    p0, p1 = LINE
    d = p1 - p0
    t = np.clip(((x - p0[0]) * d[0] + (y - p0[1]) * d[1]) / (d @ d), 0.0, 1.0)
    return np.hypot(x - p0[0] - t * d[0], y - p0[1] - t * d[1])


def coverage(inside, k=4):
    """Fraction of each pixel (centre at integer coordinates) where ``inside(x, y)`` holds."""
    yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH].astype(float)
    offsets = (np.arange(k) + 0.5) / k - 0.5
    return sum(inside(xx + dx, yy + dy) for dy in offsets for dx in offsets) / (k * k)


def textured_background(rng):
    shape = (HEIGHT, WIDTH, 3)
    low = cv2.GaussianBlur(rng.normal(0, 1, shape).astype(np.float32), (0, 0), 6) * 180
    fine = cv2.GaussianBlur(rng.normal(0, 1, shape).astype(np.float32), (0, 0), 1.5) * 40
    stripes = 15 * np.sin(np.arange(WIDTH) / 7.0)[None, :, None]
    return np.clip(np.array([120.0, 125.0, 115.0]) + low + fine + stripes, 20, 235)


def noisy(image, rng):
    return np.clip(np.rint(image + rng.normal(0, NOISE, image.shape)), 0, 255).astype(np.uint8)


def render(background, rng, person_cov, line_cov, shadow):
    lit = background * (1.0 - 0.5 * shadow)[..., None]
    xx = np.arange(WIDTH)[None, :]
    shading = (0.85 + 0.15 * np.cos((xx - ELLIPSE[0]) / 40.0))[..., None]
    image = lit * (1 - person_cov[..., None]) + PERSON_BGR * shading * person_cov[..., None]
    image = image * (1 - line_cov[..., None]) + LINE_BGR * line_cov[..., None]
    return noisy(image, rng)


@pytest.fixture(scope="module")
def scene() -> Scene:
    rng = np.random.default_rng(1)
    background = textured_background(rng)
    yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH].astype(float)
    person = ellipse_inside(xx, yy)
    person_cov = coverage(ellipse_inside)
    line_cov = coverage(lambda x, y: (line_distance(x, y) <= LINE_HALF_WIDTH) & ellipse_inside(x, y))
    cast = ellipse_inside(xx, yy, ELLIPSE[0] + 40, ELLIPSE[1] + 30, 0.9 * ELLIPSE[2], 0.8 * ELLIPSE[3])
    shadow = cv2.GaussianBlur(cast.astype(np.float32), (0, 0), 5)  # soft: a ~15 px penumbra
    frame = render(background, rng, person_cov, line_cov, shadow)
    far_from_person = cv2.distanceTransform((~person).astype(np.uint8), cv2.DIST_L2, 5) > 2
    return Scene(
        background=background,
        empty_frames=[noisy(background, rng) for _ in range(10)],
        frame=frame,
        person=person,
        shadow_only=(shadow > 0.05) & far_from_person,  # darkened by more than 2.5 %
    )


def iou(mask, truth):
    mask = mask > 0
    return (mask & truth).sum() / (mask | truth).sum()


def silhouette_of(model, frame, options=None):
    return clean_mask(model.segment(frame, Roi.full((WIDTH, HEIGHT))), options)


# Silhouettes -----------------------------------------------------------------------------------


def test_gaussian_background_silhouette_matches_the_drawn_ellipse(scene):
    model = GaussianBackground.from_frames(scene.empty_frames)
    # 0.97: the antialiased rim (~1 px wide, ~400 px long, 2 % of the 9,900 px ellipse) may
    # go either way; anything that also takes the shadow or misses part of the person fails.
    assert iou(silhouette_of(model, scene.frame), scene.person) >= 0.97


def test_shadow_stays_out_of_the_silhouette(scene):
    model = GaussianBackground.from_frames(scene.empty_frames)
    silhouette = silhouette_of(model, scene.frame) > 0
    assert (silhouette & scene.shadow_only).mean() / scene.shadow_only.mean() < 0.005


def test_without_the_shadow_test_the_shadow_becomes_person(scene):
    """Control for the two tests above: the scene's shadow is strong enough to matter."""
    options = SilhouetteOptions(shadow=False)
    model = GaussianBackground.from_frames(scene.empty_frames, options)
    silhouette = silhouette_of(model, scene.frame, options) > 0
    assert (silhouette & scene.shadow_only).sum() > 0.5 * scene.shadow_only.sum()
    assert iou(silhouette, scene.person) < 0.9


@pytest.mark.parametrize("gain", [0.7, 1.3])
def test_a_global_illumination_change_is_divided_out(scene, gain):
    frame = np.clip(np.rint(scene.frame * gain), 0, 255).astype(np.uint8)
    model = GaussianBackground.from_frames(scene.empty_frames)
    bbox = (85, 70, 235, 170)  # the ellipse's box; the ring of the region is background
    roi = Roi.from_bbox(bbox, 20, (WIDTH, HEIGHT))
    assert model.gain(roi.crop(frame), roi) == pytest.approx(gain, rel=0.03)
    silhouette = build_evidence(frame, model, bbox=bbox).full("silhouette")
    assert iou(silhouette, scene.person) >= 0.97


def test_without_gain_compensation_a_brighter_frame_is_all_person(scene):
    """Control: a 30 % brighter frame leaves most pixels outside the background's noise band."""
    frame = np.clip(np.rint(scene.frame * 1.3), 0, 255).astype(np.uint8)
    options = SilhouetteOptions(gain_ring=0)
    model = GaussianBackground.from_frames(scene.empty_frames, options)
    assert iou(silhouette_of(model, frame, options), scene.person) < 0.5


@pytest.mark.parametrize("kind", ["mog2", "knn"])
def test_opencv_subtractors_label_shadows_as_background(scene, kind):
    model = OpenCVBackground(scene.empty_frames, kind)
    silhouette = silhouette_of(model, scene.frame) > 0
    # Their shadow label takes brightness ratios down to shadow_brightness[0] = 0.35, below
    # this shadow's 0.5 (OpenCV's default, 0.5, would let the darkest part in).
    assert iou(silhouette, scene.person) >= 0.97
    assert (silhouette & scene.shadow_only).sum() < 0.005 * scene.shadow_only.sum()


def test_a_grown_region_segments_a_whole_image_subtractor_once(scene):
    """MOG2 runs on the whole image: when the region grows (the box cuts the person), the
    builder segments the image once and crops, instead of once per growth step; the evidence
    is that of the whole person."""
    model = OpenCVBackground(scene.empty_frames, "mog2")

    class Counting:
        def __init__(self, inner):
            self.inner, self.calls = inner, 0

        def apply(self, image, learningRate=-1):  # noqa: N803 (OpenCV's keyword)
            self.calls += 1
            return self.inner.apply(image, learningRate=learningRate)

    counting = Counting(model._subtractor)
    model._subtractor = counting
    cut_box = (85.0, 70.0, 150.0, 170.0)  # the left part of the ellipse only
    ev = build_evidence(scene.frame, model, cut_box)
    assert counting.calls == 1
    full = build_evidence(scene.frame, model, None)
    assert np.count_nonzero(ev.silhouette) == np.count_nonzero(full.silhouette)


def test_small_blobs_are_removed_and_the_person_kept(scene):
    mask = (scene.person * 255).astype(np.uint8)
    speckled = mask.copy()
    rng = np.random.default_rng(3)
    for x, y in rng.integers([5, 5], [WIDTH - 8, 40], (30, 2)):  # 30 blobs of 2x2 .. 4x4 px
        size = int(rng.integers(2, 5))
        speckled[y : y + size, x : x + size] = 255
    options = SilhouetteOptions(open_radius=0, close_radius=0, min_blob_area=50)
    np.testing.assert_array_equal(clean_mask(speckled, options), mask)


# Temporal median -------------------------------------------------------------------------------


def moving_object_sequence(scene, rng, n=21):
    """``n`` frames of a 40 px disc crossing the view; each pixel is covered in < 1/4 of them."""
    frames = []
    for k in range(n):
        image = scene.background.copy()
        centre = (int(20 + k * (WIDTH - 40) / (n - 1)), int(60 + 100 * k / (n - 1)))
        cv2.circle(image, centre, 20, (220, 60, 40), -1)
        frames.append(noisy(image, rng))
    return frames


def test_temporal_median_recovers_the_empty_scene_from_a_moving_object(scene):
    frames = moving_object_sequence(scene, np.random.default_rng(4))
    error = np.abs(temporal_median(frames).astype(float) - scene.background)
    # The median of 21 noisy samples has a spread of ~1.25 sigma / sqrt(21) ~ 0.8 grey levels.
    assert error.mean() < 1.5
    assert np.percentile(error, 99.9) < 6.0
    # Control: the mean keeps a ghost of the object along its path.
    ghost = np.abs(np.mean(frames, axis=0) - scene.background)
    assert ghost.max() > 20


def test_background_from_the_sequence_segments_the_person(scene):
    rng = np.random.default_rng(5)
    frames = moving_object_sequence(scene, rng)
    model = GaussianBackground.from_sequence(frames)
    yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH]
    truth = (xx - 160) ** 2 + (yy - 110) ** 2 <= 20**2  # the disc of frame 10
    assert iou(silhouette_of(model, frames[10]), truth) >= 0.95


# Edges -----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def evidence(scene):
    return build_evidence(scene.frame, GaussianBackground.from_frames(scene.empty_frames), camera="c0")


def test_edges_are_found_along_the_inner_line(evidence):
    p0, p1 = LINE
    points = p0 + np.linspace(0.0, 1.0, 200)[:, None] * (p1 - p0)
    values = evidence.sample(points).values
    # A Canny edge runs along each side of the 2 px wide line, 1 px from its centre; allow
    # 1 px more for its localisation. The D sampled there is the distance to that edge.
    assert (values <= 2.0).all()


def test_edges_are_not_found_in_the_uniform_interior_or_outside(evidence, scene):
    edges = evidence.edges > 0
    yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH].astype(float)
    depth = cv2.distanceTransform(scene.person.astype(np.uint8), cv2.DIST_L2, 5)
    interior = (depth > 3) & (line_distance(xx, yy) > 3)
    assert (edges & interior).sum() <= 0.001 * interior.sum()  # noise does not pass Canny
    assert not (edges & (evidence.silhouette == 0)).any()  # band 0: edges inside S only


# Chamfer map -----------------------------------------------------------------------------------


def brute_force_distance(features):
    """Exact Euclidean distance of every pixel centre to the nearest feature pixel centre."""
    tree = cKDTree(np.argwhere(features))
    grid = np.argwhere(np.ones_like(features, bool))
    return tree.query(grid)[0].reshape(features.shape)


def test_chamfer_is_zero_on_the_silhouette_boundary_and_on_edges(scene):
    model = GaussianBackground.from_frames(scene.empty_frames)
    evidence = build_evidence(scene.frame, model, options=EvidenceOptions(subpixel=False))
    boundary = silhouette_boundary(evidence.silhouette) > 0
    assert boundary.sum() > 300
    assert (evidence.distance[boundary] == 0).all()
    assert (evidence.distance[evidence.edges > 0] == 0).all()
    assert (evidence.distance[evidence.edges == 0] > 0).all()


@pytest.mark.parametrize("band", [0, 3])  # 0: one-transform path; 3: edges outside S, two
def test_chamfer_equals_the_exact_distance_to_silhouette_plus_distance_to_edges(scene, band):
    options = EvidenceOptions(edges=EdgeOptions(band=band), subpixel=False)
    model = GaussianBackground.from_frames(scene.empty_frames)
    ev = build_evidence(scene.frame, model, options=options)
    if band:
        assert ((ev.edges > 0) & (ev.silhouette == 0)).any()  # the two-transform path is taken
    expected = brute_force_distance(ev.silhouette > 0) + brute_force_distance(ev.edges > 0)
    # The transform is exact; float32 rounding of distances up to ~400 px is ~3e-5 px.
    np.testing.assert_allclose(ev.distance, expected, rtol=0, atol=1e-3)


def test_signed_chamfer_equals_its_formula_with_exact_distances(scene):
    """s = 2 DT(not S) - 1.5 outside, -min(DT(S) - 0.5, DT(not E_in)) inside (brute force)."""
    ev = build_evidence(scene.frame, GaussianBackground.from_frames(scene.empty_frames))
    assert ev.chamfer.signed
    inside = ev.silhouette > 0
    depth = brute_force_distance(~inside)  # inside pixel -> nearest outside pixel
    inner = (ev.edges > 0) & (depth >= INNER_EDGE_DEPTH)
    assert inner.sum() > 50  # the inner line is there
    inside_value = np.minimum(depth - 0.5, brute_force_distance(inner))
    expected = np.where(inside, -inside_value, 2.0 * brute_force_distance(inside) - 1.5)
    np.testing.assert_allclose(ev.distance, expected, rtol=0, atol=1e-3)


def test_signed_chamfer_is_zero_on_the_true_outline_where_the_paper_map_reads_one_pixel(scene):
    """Sampled on the continuous ellipse (S = pixel centres inside it), the signed map is
    unbiased to the raster's resolution: |s| median < 0.25 px, 95% < 0.5 px. The paper's map
    reads about 1 px there (bilinear between a boundary pixel's 0 and the next pixel's 2)."""
    silhouette = (scene.person * 255).astype(np.uint8)
    edges = silhouette_boundary(silhouette)
    roi = Roi(0, 0, WIDTH, HEIGHT)
    cx, cy, a, b, angle = ELLIPSE
    t = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    c, s = np.cos(angle), np.sin(angle)
    curve = np.column_stack(
        [cx + a * np.cos(t) * c - b * np.sin(t) * s, cy + a * np.cos(t) * s + b * np.sin(t) * c]
    )
    signed = np.abs(
        sample_map(signed_chamfer_from_crops(silhouette, edges, roi).distance, (0, 0), curve).values
    )
    paper = sample_map(compute_chamfer(silhouette, edges).distance, (0, 0), curve).values
    assert np.median(signed) < 0.25 and np.quantile(signed, 0.95) < 0.5
    assert np.median(paper) > 0.7
    # the sign tells the side: 1.5 px inside the curve is negative, 1.5 px outside positive
    normal = curve - (cx, cy)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    field = signed_chamfer_from_crops(silhouette, edges, roi).distance
    assert (sample_map(field, (0, 0), curve - 1.5 * normal).values < 0).all()
    assert (sample_map(field, (0, 0), curve + 1.5 * normal).values > 0).all()


def test_chamfer_matches_the_continuous_geometry_up_to_the_pixel_raster(scene):
    """D of the drawn truth against distances to the true ellipse curve and inner line.

    With S the pixel centres inside the ellipse and E its 4-boundary plus the pixels within
    0.5 px of the line's centre, each distance transform differs from the distance to the
    continuous shape by at most the Hausdorff distance between the shape and its raster
    (triangle inequality), measured here; the typical error is below half a pixel.
    """
    yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH].astype(float)
    silhouette = scene.person
    line = (line_distance(xx, yy) <= 0.5) & silhouette
    edges = (silhouette_boundary(silhouette.astype(np.uint8) * 255) > 0) | line
    D = compute_chamfer(silhouette, edges).distance

    cx, cy, a, b, angle = ELLIPSE
    t = np.linspace(0, 2 * np.pi, 40000, endpoint=False)  # 0.01 px spacing on the curve
    c, s = np.cos(angle), np.sin(angle)
    curve = np.column_stack(
        [cx + a * np.cos(t) * c - b * np.sin(t) * s, cy + a * np.cos(t) * s + b * np.sin(t) * c]
    )
    curve_tree = cKDTree(curve)
    pixels = np.column_stack([xx.ravel(), yy.ravel()])
    to_curve = curve_tree.query(pixels)[0].reshape(HEIGHT, WIDTH)
    to_line = line_distance(xx, yy)
    to_edges_geo = np.minimum(to_curve, to_line)
    geometric = np.where(silhouette, 0.0, to_curve) + to_edges_geo

    # Hausdorff distances raster <-> shape for S (through its boundary) and for E.
    boundary_px = np.argwhere(edges & ~line)[:, ::-1].astype(float)
    line_px = np.argwhere(line)[:, ::-1].astype(float)
    h_boundary = max(curve_tree.query(boundary_px)[0].max(), cKDTree(boundary_px).query(curve)[0].max())
    p0, p1 = LINE
    line_samples = p0 + np.linspace(0, 1, 2000)[:, None] * (p1 - p0)
    h_line = max(
        line_distance(line_px[:, 0], line_px[:, 1]).max(), cKDTree(line_px).query(line_samples)[0].max()
    )
    bound = np.where(silhouette, 0.0, h_boundary) + max(h_boundary, h_line) + 1e-3
    error = np.abs(D - geometric)
    # A raster stays within about a pixel of its shape (the 4-boundary lies inside the curve).
    assert h_boundary < 1.5 and h_line < 1.0
    assert (error <= bound).all()
    assert np.median(error) < 0.5


def test_roi_chamfer_equals_the_full_chamfer_where_its_nearest_feature_is_in_the_roi(scene):
    """Inside a crop a distance transform only sees the crop's features: it is never smaller
    than the full one, and equal wherever its value is below the distance to the cut border.
    With a box grown by ``margin``, that covers every value < margin inside the box."""
    silhouette = (scene.person * 255).astype(np.uint8)
    edges = silhouette_boundary(silhouette)
    cv2.line(edges, (130, 105), (195, 140), 255, 1)
    edges &= silhouette
    full = compute_chamfer(silhouette, edges)
    margin = 12.0
    bbox = (95.0, 80.0, 150.0, 160.0)  # cuts the ellipse: features lie outside the region
    roi = Roi.from_bbox(bbox, margin, (WIDTH, HEIGHT))
    cropped = compute_chamfer(silhouette, edges, roi)
    assert cropped.roi == roi and cropped.distance.shape == roi.shape
    full_in_roi = roi.crop(full.distance)
    diff = cropped.distance - full_in_roi
    assert (diff >= -1e-4).all()
    exact = cropped.distance < roi.border_distance((WIDTH, HEIGHT))
    np.testing.assert_allclose(cropped.distance[exact], full_in_roi[exact], atol=1e-4)
    # The box interior, margin away from the crop border: exact wherever D < margin.
    ii, jj = np.mgrid[0 : roi.height, 0 : roi.width]
    x, y = jj + roi.x0, ii + roi.y0
    in_box = (x >= bbox[0]) & (x <= bbox[2]) & (y >= bbox[1]) & (y <= bbox[3])
    near = in_box & (full_in_roi < margin)
    assert near.sum() > 1000
    np.testing.assert_allclose(cropped.distance[near], full_in_roi[near], atol=1e-4)
    # Control: the cut matters somewhere, so the statement above is not vacuous.
    assert diff.max() > 1.0


def test_roi_pipeline_silhouette_equals_the_full_one_away_from_the_cut(scene):
    # No gain compensation: its estimate comes from the region's ring, which the cut moves.
    silhouette_options = SilhouetteOptions(gain_ring=0)
    model = GaussianBackground.from_frames(scene.empty_frames, silhouette_options)
    full = build_evidence(scene.frame, model, options=EvidenceOptions(silhouette=silhouette_options))
    options = EvidenceOptions(margin=10.0, silhouette=silhouette_options)
    part = build_evidence(scene.frame, model, bbox=(120, 90, 200, 150), options=options)
    # Clean-up looks at most open_radius + close_radius = 3 px around a pixel.
    away = part.roi.border_distance((WIDTH, HEIGHT)) > 3
    np.testing.assert_array_equal(part.silhouette[away], part.roi.crop(full.silhouette)[away])
    assert part.roi.width * part.roi.height < 0.25 * WIDTH * HEIGHT


# No evidence and bad input ---------------------------------------------------------------------


def test_an_empty_mask_gives_no_evidence(scene):
    ev = build_evidence(scene.frame, np.zeros((HEIGHT, WIDTH), np.uint8), camera="c3")
    assert ev.empty and ev.chamfer is None and ev.distance is None
    assert "empty" in ev.reason and ev.camera == "c3"
    assert not ev.sample(np.array([[160.0, 120.0]])).valid.any()


def test_a_box_outside_the_image_gives_no_evidence(scene):
    model = GaussianBackground.from_frames(scene.empty_frames)
    ev = build_evidence(scene.frame, model, bbox=(400, 300, 500, 400))
    assert ev.empty and "outside the image" in ev.reason


def test_an_empty_scene_gives_no_evidence(scene):
    model = GaussianBackground.from_frames(scene.empty_frames)
    ev = build_evidence(noisy(scene.background, np.random.default_rng(6)), model)
    assert ev.empty


def test_a_mask_of_the_wrong_size_raises_naming_the_camera(scene):
    with pytest.raises(EvidenceError, match="'left'.*160x120"):
        build_evidence(scene.frame, np.ones((120, 160), np.uint8), camera="left")


def test_a_background_model_rejects_an_image_of_another_size(scene):
    model = GaussianBackground.from_frames(scene.empty_frames)
    with pytest.raises(EvidenceError, match="160x120"):
        build_evidence(np.zeros((120, 160, 3), np.uint8), model)


def test_the_builder_gives_every_camera_in_order_serial_or_threaded(scene):
    model = GaussianBackground.from_frames(scene.empty_frames)
    mask = (scene.person * 255).astype(np.uint8)
    images = {"b": scene.frame, "a": scene.frame, "m": scene.frame}
    bboxes = {"a": (90, 75, 230, 165)}
    with EvidenceBuilder({"a": model, "b": model}, workers=2) as threaded:
        result = threaded.frame(images, bboxes, masks={"m": mask})
    serial = EvidenceBuilder({"a": model, "b": model}).frame(images, bboxes, masks={"m": mask})
    assert list(result) == ["b", "a", "m"]
    for name in images:
        np.testing.assert_array_equal(result[name].distance, serial[name].distance)
    assert result["a"].roi != result["b"].roi  # box given for "a" only
    assert iou(result["m"].full("silhouette"), scene.person) == 1.0  # the mask, used as is
    with pytest.raises(EvidenceError, match="'z'.*no mask and no background"):
        threaded.camera("z", scene.frame)


def test_the_builder_skips_cameras_without_a_box_when_asked(scene):
    model = GaussianBackground.from_frames(scene.empty_frames)
    builder = EvidenceBuilder({"a": model, "b": model})
    images = {"a": scene.frame, "b": scene.frame}
    result = builder.frame(images, {"a": (90, 75, 230, 165), "b": None}, skip_unboxed=True)
    assert not result["a"].empty
    assert result["b"].empty and result["b"].reason == "no predicted body box"
    assert not builder.frame(images, {"b": None})["b"].empty  # default: the whole image


@pytest.mark.parametrize("bbox", [(10, 10, np.nan, 50), (50, 10, 40, 60), (1, 2, 3)])
def test_a_malformed_box_raises_naming_the_camera(scene, bbox):
    model = GaussianBackground.from_frames(scene.empty_frames)
    with pytest.raises(EvidenceError, match="camera 'c1': bbox"):
        build_evidence(scene.frame, model, bbox=bbox, camera="c1")


def test_an_image_that_is_not_uint8_raises(scene):
    with pytest.raises(EvidenceError, match="uint8"):
        build_evidence(scene.frame.astype(np.float32), np.zeros((HEIGHT, WIDTH), np.uint8))
