"""Image overlays: the predicted extremal contours drawn on the camera images (the paper's Fig. 6).

Visible contour points are drawn in green, points hidden by another body part in red; the
contour generators are drawn as polylines through their samples, anti-aliased, wider on taller
images so that they stay visible on a sheet shown scaled down (:func:`line_width`: 1 px at 480
rows, 3 px at 1080). ``crop="auto"`` cuts each view taller than 600 rows around the body
(:func:`auto_crop_size`), and :func:`add_legend` says under a sheet what the colours mean.
Images are OpenCV BGR uint8.

    images = overlay_images(body, q, rig, {"cam0": img0, ...}, crop="auto")
    sheet = add_legend(contact_sheet(images, labels={"cam0": "cam0  frame 12", ...}))
    write_video("overlay.mp4", frames, fps=30)
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import cv2
import numpy as np

from tracker.body.body import Body
from tracker.camera.rig import Rig
from tracker.contours.extremal import extremal_contours
from tracker.contours.records import Contours
from tracker.errors import TrackerError

#: BGR colours of visible and hidden contour points.
VISIBLE_BGR = (60, 220, 60)
HIDDEN_BGR = (60, 60, 235)
_SHIFT = 4  # cv2 sub-pixel drawing: coordinates in 1/16 px
#: Image rows per pixel of contour line width (:func:`line_width`).
ROWS_PER_LINE_PX = 400
#: Height of the tiles of ``crop="auto"``, at most (pixels), and their width / height: a
#: standing person's box with a margin (:func:`auto_crop_size`).
AUTO_CROP_ROWS = 600
AUTO_CROP_ASPECT = 0.6
#: What a sheet's legend lists by default (:func:`add_legend`): (text, BGR line colour or None).
LEGEND = (
    ("visible contour", VISIBLE_BGR),
    ("hidden contour (another part in front)", HIDDEN_BGR),
    ("top left: camera, take frame", None),
)


def line_width(height: int) -> int:
    """Contour line width in pixels for an image of ``height`` rows: ``max(1, round(height /
    400))``, so that lines stay visible on a large image shown scaled down."""
    return max(1, int(round(int(height) / ROWS_PER_LINE_PX)))


def auto_crop_size(width: int, height: int) -> tuple[int, int] | None:
    """The tile (width, height) of ``crop="auto"`` for an image of that size: None (the whole
    image) up to :data:`AUTO_CROP_ROWS` rows, where a sheet of whole frames stays a reasonable
    picture; taller images (HD) are cut around the body into tiles of that many rows, 0.6 as
    wide as tall (a standing person with a margin)."""
    if int(height) <= AUTO_CROP_ROWS:
        return None
    return int(round(AUTO_CROP_ROWS * AUTO_CROP_ASPECT)), AUTO_CROP_ROWS


def _as_bgr(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise ValueError(f"image: expected uint8, got {image.dtype}")
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"image: expected (H, W) or (H, W, 3), got shape {image.shape}")
    return image.copy()


def contour_segments(contours: Contours, camera: int) -> tuple[np.ndarray, np.ndarray]:
    """The contour generators of one camera as image segments.

    Args:
        contours: from ``extremal_contours``.
        camera: camera index in the rig.

    Returns:
        segments: (S, 2, 2) pixel end points of consecutive samples on one generator line;
        visible: (S,) True where both end points are visible.
    """
    sel = np.flatnonzero(contours.camera == camera)
    if len(sel) < 2:
        return np.zeros((0, 2, 2)), np.zeros(0, bool)
    a, b = sel[:-1], sel[1:]
    same = (contours.cone[a] == contours.cone[b]) & (contours.line[a] == contours.line[b])
    a, b = a[same], b[same]
    segments = np.stack([contours.points[a], contours.points[b]], axis=1)
    return segments, contours.visible[a] & contours.visible[b]


def draw_contours(
    image: np.ndarray,
    contours: Contours,
    camera: int,
    *,
    visible_bgr=VISIBLE_BGR,
    hidden_bgr=HIDDEN_BGR,
    thickness: int | None = None,
    show_hidden: bool = True,
    antialias: bool = True,
) -> np.ndarray:
    """A copy of ``image`` with one camera's predicted contours drawn on it.

    Args:
        image: (H, W, 3) BGR or (H, W) grey uint8, the camera's frame.
        contours: ``extremal_contours(body, q, rig)``.
        camera: the camera's index in the rig.
        visible_bgr: colour of visible contour segments.
        hidden_bgr: colour of hidden ones (drawn first, under the visible ones).
        thickness: line width, pixels; None: :func:`line_width` of the image's height.
        show_hidden: draw the hidden segments too.
        antialias: anti-aliased lines (else 8-connected pixels only).

    Returns:
        (H, W, 3) BGR uint8.
    """
    out = _as_bgr(image)
    thickness = line_width(out.shape[0]) if thickness is None else int(thickness)
    segments, visible = contour_segments(contours, camera)
    fixed = np.round(segments * (1 << _SHIFT)).astype(np.int64)
    line_type = cv2.LINE_AA if antialias else cv2.LINE_8
    passes = [(~visible, hidden_bgr)] if show_hidden else []
    passes.append((visible, visible_bgr))
    for sel, colour in passes:
        for (x0, y0), (x1, y1) in fixed[sel]:
            cv2.line(out, (int(x0), int(y0)), (int(x1), int(y1)), colour, thickness, line_type, _SHIFT)
    return out


def overlay_images(
    body: Body,
    q: np.ndarray,
    rig: Rig,
    images: Mapping[str, np.ndarray],
    *,
    samples_per_line: int = 20,
    crop: tuple[int, int] | str | None = None,
    **draw_options,
) -> dict[str, np.ndarray]:
    """Draw the contours predicted at q on the frame of every camera given.

    Args:
        body: the body model.
        q: (nq,) configuration.
        rig: the cameras (names key ``images``).
        images: ``{camera name: (H, W, 3) BGR or (H, W) grey uint8}``; a subset of the rig.
        samples_per_line: contour samples per generator line.
        crop: (width, height) in pixels: cut each image around the body's contours (with a
            margin, at that aspect ratio) and resize it to this size; "auto": images taller
            than :data:`AUTO_CROP_ROWS` to :func:`auto_crop_size`; None keeps whole images.
        draw_options: passed to :func:`draw_contours`.

    Returns:
        ``{camera name: (H, W, 3) BGR}`` in the order of ``images``.
    """
    unknown = [name for name in images if name not in rig.names]
    if unknown:
        raise TrackerError(f"overlay: cameras {unknown} are not in the rig; cameras: {', '.join(rig.names)}")
    contours = extremal_contours(
        body, np.asarray(q, float), rig, samples_per_line=samples_per_line, sliding=False
    )
    out = {}
    boxes = contours.bounding_boxes(len(rig)) if crop is not None else None
    for name, img in images.items():
        j = rig.names.index(name)
        drawn = draw_contours(img, contours, j, **draw_options)
        if boxes is None:
            out[name] = drawn
        else:
            size = auto_crop_size(drawn.shape[1], drawn.shape[0]) if crop == "auto" else crop
            out[name] = drawn if size is None else crop_around(drawn, boxes[j], size)
    return out


def crop_around(
    image: np.ndarray, box: np.ndarray, size: tuple[int, int], margin: float = 0.12
) -> np.ndarray:
    """The part of ``image`` around ``box`` (x0, y0, x1, y1 pixels; NaN: the whole image), grown
    by ``margin`` of its size, widened to the aspect ratio of ``size`` = (width, height), kept
    inside the image, and resized to ``size``."""
    h, w = image.shape[:2]
    tw, th = int(size[0]), int(size[1])
    if tw <= 0 or th <= 0:
        raise ValueError(f"crop size must be positive, got {size}")
    if not np.all(np.isfinite(box)):
        box = np.array([0.0, 0.0, w - 1.0, h - 1.0])
    x0, y0, x1, y1 = (float(v) for v in box)
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    bw, bh = (x1 - x0) * (1 + 2 * margin) + 4, (y1 - y0) * (1 + 2 * margin) + 4
    aspect = tw / th
    bw, bh = max(bw, bh * aspect), max(bh, bw / aspect)
    scale = min(1.0, w / bw, h / bh)  # the crop cannot be larger than the image
    bw, bh = bw * scale, bh * scale
    left = int(round(np.clip(cx - bw / 2, 0, w - bw)))
    top = int(round(np.clip(cy - bh / 2, 0, h - bh)))
    piece = image[top : top + max(1, int(round(bh))), left : left + max(1, int(round(bw)))]
    interp = cv2.INTER_AREA if piece.shape[0] > th else cv2.INTER_LINEAR
    return cv2.resize(piece, (tw, th), interpolation=interp)


def label_image(image: np.ndarray, text: str, *, scale: float | None = None) -> np.ndarray:
    """A copy of ``image`` with ``text`` on a dark band at its top left."""
    out = _as_bgr(image)
    h, w = out.shape[:2]
    scale = scale if scale is not None else max(0.35, min(w, h) / 600)
    thick = max(1, int(round(scale * 2)))
    (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
    pad = max(2, int(4 * scale))
    cv2.rectangle(out, (0, 0), (min(w - 1, tw + 2 * pad), th + base + 2 * pad), (30, 30, 30), -1)
    cv2.putText(
        out, text, (pad, pad + th), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), thick, cv2.LINE_AA
    )
    return out


def add_legend(
    image: np.ndarray,
    entries=LEGEND,
    *,
    scale: float | None = None,
    background=(255, 255, 255),
) -> np.ndarray:
    """``image`` with a legend band below it: per entry a short line in its colour (None: text
    only) and its text, in rows as wide as the image.

    Args:
        image: (H, W, 3) BGR or (H, W) grey uint8 (a contact sheet).
        entries: (text, BGR colour or None) pairs; default :data:`LEGEND`.
        scale: font scale; None: from the image's size (about the tiles' labels,
            :func:`label_image`), smaller where an entry would not fit the width.
        background: BGR of the band.

    Returns:
        (H + band, W, 3) BGR uint8.
    """
    out = _as_bgr(image)
    w = out.shape[1]
    if scale is None:  # about the tiles' labels' (label_image), and the longest entry fits the width
        scale = max(0.35, min(out.shape[:2]) / 900)
        widest = max(
            cv2.getTextSize(t, cv2.FONT_HERSHEY_SIMPLEX, 1.0, 2)[0][0] + (60 if c else 0) for t, c in entries
        )
        scale = max(0.25, min(scale, 0.95 * w / max(widest, 1)))
    thick = max(1, int(round(scale * 2)))
    (_, text_h), base = cv2.getTextSize("Ag", cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
    pad, swatch = max(3, int(round(8 * scale))), max(12, int(round(40 * scale)))
    row_h = text_h + base + 2 * pad
    placed, x, row = [], pad, 0
    for text, colour in entries:
        (tw, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
        need = (swatch + pad if colour is not None else 0) + tw + 2 * pad
        if x > pad and x + need > w:
            x, row = pad, row + 1
        placed.append((x, row, text, colour))
        x += need
    band = np.empty((row_h * (row + 1), w, 3), np.uint8)
    band[:] = background
    width = max(2, line_width(out.shape[0]), int(round(3 * scale)))
    for x, r, text, colour in placed:
        y = r * row_h + pad + text_h // 2 + 1  # the text's middle
        if colour is not None:
            cv2.line(band, (x, y), (x + swatch, y), colour, width, cv2.LINE_AA)
            x += swatch + pad
        cv2.putText(band, text, (x, r * row_h + pad + text_h), cv2.FONT_HERSHEY_SIMPLEX, scale,
                    (40, 40, 40), thick, cv2.LINE_AA)  # fmt: skip
    return np.vstack([out, band])


def contact_sheet(
    images: Mapping[str, np.ndarray] | Iterable[np.ndarray],
    labels: Mapping[str, str] | Iterable[str] | None = None,
    *,
    columns: int | None = None,
    gap: int = 4,
    background=(255, 255, 255),
) -> np.ndarray:
    """Tile images into one picture, each with its label.

    Images of different sizes (cameras of mixed resolutions or orientations) each sit centred
    in a cell of the largest width and height, on the background colour; none is resampled.

    Args:
        images: a mapping (its keys are the default labels) or a sequence of images.
        labels: text per image (mapping by key, or a sequence); None: the keys, or nothing.
        columns: tiles per row (default: all in one row up to 3, else about square).
        gap: pixels between tiles.
        background: BGR of the gaps.

    Returns:
        (H', W', 3) BGR uint8.
    """
    if isinstance(images, Mapping):
        keys = list(images)
        tiles = [_as_bgr(images[k]) for k in keys]
        if labels is None:
            texts = keys
        elif isinstance(labels, Mapping):
            texts = [labels.get(k, k) for k in keys]
        else:
            texts = list(labels)
    else:
        tiles = [_as_bgr(im) for im in images]
        texts = [] if labels is None else list(labels.values() if isinstance(labels, Mapping) else labels)
    if not tiles:
        raise ValueError("contact_sheet: no images")
    if texts and len(texts) != len(tiles):
        raise ValueError(f"contact_sheet: {len(texts)} labels for {len(tiles)} images")
    if texts:
        tiles = [label_image(t, s) for t, s in zip(tiles, texts, strict=True)]
    n = len(tiles)
    cols = columns or (n if n <= 3 else int(np.ceil(np.sqrt(n))))
    rows = int(np.ceil(n / cols))
    h = max(t.shape[0] for t in tiles)
    w = max(t.shape[1] for t in tiles)
    sheet = np.empty((rows * h + (rows - 1) * gap, cols * w + (cols - 1) * gap, 3), np.uint8)
    sheet[:] = background
    for i, tile in enumerate(tiles):
        r, c = divmod(i, cols)
        th, tw = tile.shape[:2]
        y, x = r * (h + gap) + (h - th) // 2, c * (w + gap) + (w - tw) // 2
        sheet[y : y + th, x : x + tw] = tile
    return sheet


def write_video(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: float) -> int:
    """Write BGR frames (all the same size) to a video file; returns the number of frames.

    The codec follows the extension: ``.mp4`` (mp4v), ``.avi`` (MJPG).

    Raises:
        TrackerError: OpenCV cannot open a writer for that file, or the frames differ in size.
    """
    path = Path(path)
    codecs = {".mp4": "mp4v", ".m4v": "mp4v", ".mov": "mp4v", ".avi": "MJPG"}
    if path.suffix.lower() not in codecs:
        raise TrackerError(f"{path}: video extension must be one of {', '.join(codecs)}")
    writer, size, count = None, None, 0
    try:
        for frame in frames:
            frame = _as_bgr(frame)
            if writer is None:
                size = (frame.shape[1], frame.shape[0])
                writer = cv2.VideoWriter(
                    str(path), cv2.VideoWriter_fourcc(*codecs[path.suffix.lower()]), fps, size
                )
                if not writer.isOpened():
                    raise TrackerError(
                        f"{path}: OpenCV cannot write this video (codec {codecs[path.suffix.lower()]})"
                    )
            elif (frame.shape[1], frame.shape[0]) != size:
                raise TrackerError(
                    f"{path}: frame {count} is {frame.shape[1]}x{frame.shape[0]}, expected {size}"
                )
            writer.write(frame)
            count += 1
    finally:
        if writer is not None:
            writer.release()
    if count == 0:
        raise TrackerError(f"{path}: no frames to write")
    return count
