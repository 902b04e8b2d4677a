"""Subject calibration and whole clips: ``calibrate_segments`` and ``fit_subject`` scale the
body's segments to the median keypoint distances of a clip, then refine them so that the fitted
poses reproduce those distances; ``fit_sequence`` retargets a whole clip, each frame
warm-started from the previous one, with a cold start tried when a keypoint's residual grows.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable, Mapping

import numpy as np

from tracker.body.body import Body, segment_lengths_of
from tracker.errors import FormatError, TrackingError
from tracker.ik.keypoints import IkResult, fit_keypoints
from tracker.io.trc import Trc, read_trc

Frames = Trc | str | os.PathLike | Mapping[str, np.ndarray] | Iterable[Mapping[str, np.ndarray]]


def calibrate_segments(trc_or_frames: Frames, *, frames=None, symmetric: bool = False) -> dict[str, float]:
    """Segment lengths of a subject: the median over frames of the keypoint distances.

    Args:
        trc_or_frames: a Trc, a TRC path, one frame or an iterable of frames
            (``{name: (3,) metres}``).
        frames: optional selection of frames (slice or indices).
        symmetric: give both sides of a sided segment the mean of their two medians.

    Returns:
        Segment name -> metres, keys as ``tracker.body.SEGMENTS`` with ``_r`` / ``_l`` on the
        sided ones ("thigh_r", "trunk", "hip_width", ...); segments never measured are absent.

    Raises:
        TrackingError: when no segment can be measured in any frame.
    """
    samples: dict[str, list[float]] = {}
    for points in _frames_of(trc_or_frames, frames):
        for k, v in segment_lengths_of(points).items():
            samples.setdefault(k, []).append(v)
    if not samples:
        raise TrackingError(
            "calibrate_segments: no segment measurable (each misses a keypoint in every frame)"
        )
    out = {k: float(np.median(v)) for k, v in samples.items()}
    if symmetric:
        for k in [k for k in out if k.endswith("_r") and k[:-2] + "_l" in out]:
            out[k] = out[k[:-2] + "_l"] = 0.5 * (out[k] + out[k[:-2] + "_l"])
    return out


def fit_subject(
    body: Body, trc_or_frames: Frames, *, frames=None, symmetric: bool = False, refine: int = 2, **options
) -> Body:
    """The body scaled to a subject.

    First ``body.scaled(segments=calibrate_segments(...))``. Those lengths are measured between
    keypoints at the neutral pose, but a fitted pose can shorten a segment whose keypoints the
    joints move relative to each other: the shared clips' shoulders sit above the neck base,
    which the body reaches by raising its clavicles, and that narrows its shoulders. So then,
    ``refine`` times: fit up to 20 frames evenly spread over the selection (warm-started)
    and multiply each segment's length by (measured median) / (median between the fitted
    keypoints). The body whose fits have the lowest mean residual is returned.

    Args:
        body: the body (left untouched).
        trc_or_frames, frames, symmetric: as calibrate_segments.
        refine: refinement rounds (0: the plain calibration).
        **options: passed to fit_keypoints for the refinement fits.

    Returns:
        The scaled body.
    """
    if isinstance(trc_or_frames, (str, os.PathLike)):
        trc_or_frames = read_trc(trc_or_frames)
    points = _frames_of(trc_or_frames, frames)
    # a Trc's rows, for errors that name the file's frame
    rows = _frame_indices(trc_or_frames.n_frames, frames) if isinstance(trc_or_frames, Trc) else None
    measured = calibrate_segments(points, symmetric=symmetric)
    segments = dict(measured)
    scaled = body.scaled(segments=segments)
    if refine <= 0:
        return scaled
    step = max(1, -(-len(points) // 20))
    sample = points[::step]
    trc, sample_rows = (trc_or_frames, rows[::step]) if rows is not None else (None, None)
    best = None
    for round_ in range(refine + 1):
        results = _fit_frames(scaled, sample, True, None, options, trc, sample_rows)
        score = float(np.mean([r.mean for r in results]))
        if best is None or score < best[0]:
            best = score, scaled
        if round_ == refine:
            break
        fitted = [dict(zip(scaled.keypoint_names, scaled.keypoints(r.q), strict=True)) for r in results]
        lengths = calibrate_segments(fitted, symmetric=symmetric)
        segments = {k: v * measured[k] / lengths[k] for k, v in segments.items() if k in lengths}
        scaled = body.scaled(segments=segments)
    return best[1]


def fit_sequence(
    body: Body,
    trc: Trc | str | os.PathLike,
    *,
    scale: bool = True,
    warm_start: bool = True,
    frames=None,
    restart: float | None = 0.01,
    **options,
) -> tuple[Body, np.ndarray, list[IkResult]]:
    """Retarget a TRC clip onto the body, frame by frame.

    Args:
        body: the body.
        trc: a Trc or a TRC path.
        scale: first scale the body to the clip (``fit_subject`` on the selected frames).
        warm_start: start each frame from the previous solution (and use it as the prior);
            else every frame is a cold start.
        frames: selection of frames (slice or indices); None for all.
        restart: metres. A warm start can be carried into a poor minimum (an arm spun the
            wrong way while straight, then bent): when a keypoint's residual has grown by more
            than this since the last check (or the first frame), a cold start is tried too and
            the fit with the lower rms kept; its residuals become the reference. None: never.
        **options: passed to fit_keypoints (weights, regularization, max_iter, tol, damping).

    Returns:
        (body, qs, results): the (scaled) body, the configurations (F, nq) and the per-frame
        IkResult, for the F selected frames. Keypoints missing in some frames are named in one
        warning with their frame counts.

    Raises:
        TrackingError: a frame cannot be fitted (too few keypoints, or no pelvis keypoints for
            the first frame); the message names the frame (``frame 0 (Frame# 1)``: its row and
            the file's Frame#) and the file when ``trc`` is a path.
    """
    path = trc if isinstance(trc, (str, os.PathLike)) else None
    if path is not None:
        trc = read_trc(path)
    if not isinstance(trc, Trc):
        raise FormatError(f"fit_sequence: expected a Trc or a TRC path, got {type(trc).__name__}")
    sel = _frame_indices(trc.n_frames, frames)
    if len(sel) == 0:
        raise FormatError("fit_sequence: the frame selection is empty")
    try:
        if scale:
            body = fit_subject(body, trc, frames=sel)
        results = _fit_frames(body, [trc.frame(int(i)) for i in sel], warm_start, restart, options, trc, sel)
    except TrackingError as exc:  # names the file's frame: say which file
        raise TrackingError(f"{path}: {exc}" if path is not None else str(exc)) from None
    missing: dict[str, int] = {}
    for r in results:
        for name in r.missing:
            missing[name] = missing.get(name, 0) + 1
    if missing:
        listing = ", ".join(f"{k} ({v} frame{'s' if v > 1 else ''})" for k, v in missing.items())
        warnings.warn(f"fit_sequence: keypoints missing or NaN, fitted without them: {listing}", stacklevel=2)
    return body, np.array([r.q for r in results]), results


def _fit_frames(body, frames, warm_start, restart, options, trc=None, rows=None) -> list[IkResult]:
    """Fit frames in order, warm-started, with the cold-start check of fit_sequence."""
    results, q, reference = [], None, None
    for n, points in enumerate(frames):
        try:
            r = fit_keypoints(body, points, q if warm_start else None, warn=False, **options)
            if q is None:
                reference = r.residuals
            elif (
                warm_start
                and restart is not None
                and any(d > reference.get(k, np.inf) + restart for k, d in r.residuals.items())
            ):
                cold = fit_keypoints(body, points, None, warn=False, **options)
                r = cold if cold.rms < r.rms else r
                reference = r.residuals
        except TrackingError as exc:  # the file's frame (its row, 0-based, and its Frame#)
            where = (
                f"frame {int(rows[n])} (Frame# {int(trc.frame_numbers[rows[n]])})" if trc else f"frame {n}"
            )
            raise TrackingError(f"{where}: {ik_reason(exc)}") from None
        q = r.q
        results.append(r)
    return results


def ik_reason(exc: Exception) -> str:
    """An IK error's message without the name of the function that raised it
    (``fit_keypoints: ...``): what a caller puts after the file and the frame it names."""
    return str(exc).removeprefix("fit_keypoints: ")


def _frames_of(trc_or_frames: Frames, frames=None) -> list[Mapping[str, np.ndarray]]:
    if isinstance(trc_or_frames, (str, os.PathLike)):
        trc_or_frames = read_trc(trc_or_frames)
    if isinstance(trc_or_frames, Trc):
        return [trc_or_frames.frame(int(i)) for i in _frame_indices(trc_or_frames.n_frames, frames)]
    if isinstance(trc_or_frames, Mapping):
        return [trc_or_frames]
    out = list(trc_or_frames)
    return out if frames is None else [out[int(i)] for i in _frame_indices(len(out), frames)]


def _frame_indices(n: int, frames) -> np.ndarray:
    """(F,) row indices of a selection (None: all, a slice, or integer indices; negative ok)."""
    if frames is None:
        return np.arange(n)
    if isinstance(frames, slice):
        return np.arange(n)[frames]
    sel = np.atleast_1d(np.asarray(frames))
    if sel.dtype.kind not in "iu":
        raise FormatError(f"frames must be a slice or integer indices, got {sel.dtype} values")
    bad = sel[(sel >= n) | (sel < -n)]
    if len(bad):
        raise FormatError(f"frames {bad.tolist()} out of range for a clip of {n} frames")
    return np.where(sel < 0, sel + n, sel)
