"""Plots of a tracking run (matplotlib, PNG): per-frame RMS chamfer distance, solver iterations
and, where ground truth exists, the per-frame MPJPE.

matplotlib is used through its object API with the Agg canvas: no pyplot, no global backend
change, nothing at import of ``viz``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from tracker.io.results import Results
from tracker.pipeline.evaluation import Evaluation

#: File name of the run figure in the output folder.
RUN_FIGURE = "tracking.png"


def _column(results: Results, key: str) -> np.ndarray:
    values = []
    for row in results.diagnostics:
        try:
            values.append(float(row.get(key) or "nan"))
        except ValueError:
            values.append(np.nan)
    out = np.full(len(results.frames), np.nan)
    out[: len(values)] = values[: len(out)]
    return out


def plot_run(
    results: Results, evaluation: Evaluation | None, out_dir: str | os.PathLike, *, dpi: int = 100
) -> list[Path]:
    """Write the run's figure (:func:`run_figure`) into ``out_dir``.

    Args:
        results: the run (``read_results``).
        evaluation: ``evaluate_run`` against the truth, or None (then no MPJPE panel).
        out_dir: folder for the PNG (created).
        dpi: resolution; the figure is 8 inches wide, 2 inches per panel.

    Returns:
        the paths written: ``[out_dir / "tracking.png"]``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / RUN_FIGURE
    run_figure(results, evaluation, dpi=dpi).savefig(path)
    return [path]


def run_figure(results: Results, evaluation: Evaluation | None = None, *, dpi: int = 100):
    """The run's figure (a matplotlib Figure on an Agg canvas): one panel per quantity against
    the frame number, flagged frames shaded red, each panel's mean dashed."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    frames = np.asarray(results.frames)
    rms = _column(results, "rms_px")
    iterations = _column(results, "iterations")
    failed = np.array([r.get("failed") == "1" for r in results.diagnostics][: len(frames)], bool)
    failed = np.pad(failed, (0, len(frames) - len(failed)))
    panels = [
        ("RMS chamfer distance [px]", rms, "tab:blue"),
        ("iterations [per frame]", iterations, "tab:orange"),
    ]
    if evaluation is not None and len(evaluation.per_frame_mm) == len(frames):
        panels.append(("MPJPE [mm]", np.asarray(evaluation.per_frame_mm, float), "tab:green"))

    fig = Figure(figsize=(8.0, 0.6 + 2.0 * len(panels)), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (label, values, colour) in zip(axes, panels, strict=True):
        if values is iterations:
            ax.bar(frames, values, width=0.8, color=colour)
        else:
            ax.plot(frames, values, color=colour, lw=1.4, marker="." if len(frames) <= 60 else None)
        finite = values[np.isfinite(values)]
        if finite.size:
            ax.axhline(
                float(np.mean(finite)), color="0.4", lw=0.8, ls="--", label=f"mean {np.mean(finite):.2f}"
            )
            ax.legend(loc="upper right", fontsize=8, frameon=False)
            ax.set_ylim(0, max(float(finite.max()) * 1.15, 1e-6))
        for f in frames[failed]:
            ax.axvspan(f - 0.5, f + 0.5, color="tab:red", alpha=0.25, lw=0)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("frame")
    title = f"tracking run: {len(frames)} frames"
    if failed.any():
        title += f", {int(failed.sum())} flagged (red)"
    if evaluation is not None:
        title += f", MPJPE {evaluation.mpjpe_mm:.1f} mm"
    axes[0].set_title(title, fontsize=10)
    return fig
