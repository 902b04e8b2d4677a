"""Image overlays: the predicted extremal contours drawn on the camera images (the paper's Fig. 6).

Visible contour points are drawn in green, points hidden by another body part in red; the
contour generators are drawn as polylines through their samples. Images are OpenCV BGR uint8.

    images = overlay_images(body, q, rig, {"cam0": img0, ...})
    sheet = contact_sheet(images, labels={"cam0": "cam0  frame 12", ...})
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
    thickness: int = 1,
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
        thickness: line width, pixels.
        show_hidden: draw the hidden segments too.
        antialias: anti-aliased lines (else 8-connected pixels only).

    Returns:
        (H, W, 3) BGR uint8.
    """
    out = _as_bgr(image)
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
    crop: tuple[int, int] | None = None,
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
            margin, at that aspect ratio) and resize it to this size; None keeps whole images.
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
        out[name] = drawn if boxes is None else crop_around(drawn, boxes[j], crop)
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
