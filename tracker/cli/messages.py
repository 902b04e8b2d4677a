"""What the ``tracker`` commands print beside their reports: the tracking progress bar
(``Progress``), ``next:`` commands that paste into a shell as they are, what a resumed run
continued from, which calibration a take uses, and what ``tracker demo`` does with its output
folder.

A ``next:`` line is one shell command, every word quoted as a POSIX shell needs it
(``shlex.quote``: a path with spaces stays one argument), then ``  # why``, a shell comment::

    next: tracker overlay 'my result' --frame 0 --sheet sheet.png  # the fit drawn on every view

so that ``shlex.split(line.removeprefix("next: "), comments=True)`` is the command's argv.
"""

from __future__ import annotations

import shlex
import shutil
from pathlib import Path

from tracker.errors import TrackerError


class Progress:
    """A progress bar (tqdm, on a terminal only) with the RMS chamfer distance and flags."""

    def __init__(self, label: str, enabled: bool = True):
        self.label = label
        self.enabled = enabled
        self.n = 0
        self._bar = None

    def __call__(self, outcome, total: int) -> None:
        from tracker.util.progress import progress_bar

        self.n += 1
        done = min(outcome.frame + 1, total)
        if self._bar is None:
            self._bar = progress_bar(self.label, total, self.enabled)
        rms = outcome.fit.rms_px if outcome.fit else float("nan")
        flag = f" [{'|'.join(outcome.flags)}]" if outcome.flags else ""
        self._bar.set_postfix_str(f"RMS {rms:4.2f} px{flag}", refresh=False)
        self._bar.update(done - self._bar.n)
        if done >= total:
            self._bar.close()


def next_line(*words, why: str = "") -> str:
    """``next: <words, shell-quoted>[  # why]``."""
    line = "next: " + " ".join(shlex.quote(str(w)) for w in words)
    return f"{line}  # {why}" if why else line


def result_next_lines(result: Path, truth: Path | None = None, view: bool = False) -> str:
    """The ``next:`` lines after a result is written, one string, one line each: its overlay;
    its evaluation against ``truth`` (a TRC) when given and present; its 3-D view with ``view``."""
    lines = [next_line("tracker", "overlay", result, "--frame", "0", "--sheet", "sheet.png",
                       why="the fit drawn on every view")]  # fmt: skip
    if truth is not None and Path(truth).is_file():
        lines.append(
            next_line("tracker", "eval", result, "--truth", truth, why="errors against the ground truth")
        )
    if view:
        lines.append(next_line("tracker", "view", result, "--html", "viewer.html", why="the motion in 3-D"))
    return "\n".join(lines)


def frames_said(summary: dict) -> str:
    """How many frames a run tracked, and at what rate, for the report's first line; a resumed
    run names the frame it continued from, a finished one that nothing was left."""
    frames, start = int(summary["frames"]), int(summary.get("resumed_from", 0) or 0)
    if start and start >= frames:
        return f"nothing left to track: {frames} frames already done"
    rate = f"{frames - start} frames at {summary['fps']:.1f} fps"
    return f"{rate} after resuming at frame {start} ({frames} in the result)" if start else rate


def resuming_line(command: str, out: Path, start: int, total: int) -> str | None:
    """Said when a resume starts (``track_take(on_resume=...)``): the frame it continues
    from; None when nothing is left (the report says so)."""
    if start >= total:
        return None
    kept = "frame 0" if start == 1 else f"frames 0-{start - 1}"
    return f"{command}: resuming at frame {start} of {total} ({kept} kept from the interrupted run in {out})"


def calibration_line(command: str, take: Path) -> str | None:
    """One line naming the calibration file when it is not the take's own (a session's shared
    one, found in a folder above, ``tracker.io.take_calibration.calibration_path``); None when
    it is the take's, or when there is none (the command's own error says so)."""
    from tracker.io.take_calibration import calibration_path

    try:
        path = calibration_path(take).resolve()
    except TrackerError:
        return None
    own = Path(take).resolve()
    if own in path.parents:
        return None
    return f"{command}: calibration: {path} (shared, found above the take folder {take})"


#: What ``tracker demo`` writes in its --out folder.
DEMO_PARTS = ("take", "result")


def prepare_demo_out(out: Path, force: bool) -> str | None:
    """Make ``out`` ready for ``tracker demo``: missing or empty, it is used; holding a previous
    demo's take/ and result/ only, those are removed first (the returned line says so); holding
    anything else, refused unless ``force`` (then take/ and result/ alone are replaced, the rest
    stays). A re-run of the demo is the common case and loses nothing the user made; another
    folder given by mistake as --out is not emptied.

    Raises:
        TrackerError: ``out`` is a file, or holds other things and ``force`` is False.
    """
    if out.exists() and not out.is_dir():
        raise TrackerError(f"{out}: is a file, the demo needs a folder (--out)")
    entries = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    if not entries:
        return None
    others = [n for n in entries if n not in DEMO_PARTS]
    if others and not force:
        listed = ", ".join(others[:5]) + (f" and {len(others) - 5} more" if len(others) > 5 else "")
        raise TrackerError(
            f"{out}: not empty and not a previous demo's folder (it holds {listed}): give another --out, "
            "or --force to replace take/ and result/ in it (the rest is left alone)"
        )
    replaced = [n for n in DEMO_PARTS if (out / n).exists()]
    for name in replaced:
        target = out / name
        shutil.rmtree(target) if target.is_dir() else target.unlink()
    if not replaced:
        return None
    return f"demo: replacing the previous demo's {' and '.join(n + '/' for n in replaced)} in {out.resolve()}"


def shape_line(command: str, out: Path) -> str | None:
    """What the run's shape calibration did (run.json's ``calibration``): its gain and whether
    the calibrated body is the one tracked; None without a calibration."""
    import json

    try:
        rep = json.loads((Path(out) / "run.json").read_text()).get("calibration")
    except (OSError, ValueError):
        return None
    if not rep or "gain" not in rep:
        return None
    gain = f"its shape removes {100 * rep['gain']:.1f}% of the silhouettes' cost"
    if rep.get("adopted") or rep.get("forced"):
        return f"{command}: shape calibrated on {len(rep['frames'])} frames ({gain}): tracked with it (body.urdf)"
    return (f"{command}: shape calibrated on {len(rep['frames'])} frames ({gain}, under "
            f"{100 * rep['min_gain']:.0f}%): the start body fits, tracked with it")  # fmt: skip


def mismatch_line(command: str, mismatch: dict, out: Path | None = None) -> str:
    """The one line for a take whose every frame sits above the absolute thresholds
    (summary.json's ``model_mismatch``, ``tracker.track.floor.whole_take_mismatch``); when the
    run's body is calibrated already (``out``'s run.json), the advice says so."""
    import json

    advice = mismatch["advice"]
    try:
        rep = json.loads((Path(out) / "run.json").read_text()).get("calibration") if out else None
    except (OSError, ValueError):
        rep = None
    if rep and (rep.get("adopted") or rep.get("forced")):
        advice = ("the body was calibrated and still does not fit: look at the overlays (tracker overlay) "
                  "for a lost limb or a second person in the silhouettes")  # fmt: skip
    parts = []
    if "median_disagreement" in mismatch:
        parts.append(f"silhouette disagreement {100 * mismatch['median_disagreement']:.1f}% "
                     f"(a fitting body: under {100 * mismatch['disagreement_threshold']:.0f}%)")  # fmt: skip
    if "median_unexplained" in mismatch:
        parts.append(f"outline unexplained {100 * mismatch['median_unexplained']:.1f}% "
                     f"(under {100 * mismatch['unexplained_threshold']:.0f}%)")  # fmt: skip
    return (f"{command}: model mismatch over the whole take, median {', '.join(parts)}: frames are judged "
            f"against the take's own floor; {advice}")  # fmt: skip


def track_report(summary: dict, out: Path, take: Path) -> list[str]:
    """A few lines saying what a run did (summary.json holds the numbers)."""
    from tracker.io.flags import FAILURE_FLAGS, describe_flag

    counts = summary.get("flag_counts", {})
    # each flag with its meaning in plain words; docs/formats.md, "Frame flags", says what to do
    failures = ", ".join(f"{k} {v} ({describe_flag(k)})" for k, v in counts.items() if k in FAILURE_FLAGS)
    notes = ", ".join(f"{k} {v} ({describe_flag(k)})" for k, v in counts.items() if k not in FAILURE_FLAGS)
    lines = [
        f"track: {frames_said(summary)}, median "
        f"{summary['median_iterations']:g} iterations per frame, RMS chamfer {summary['rms_px_mean']:.2f} px "
        "(mean distance of the model's contours to the image's edges; about 1 px is a good fit)",
        f"track: flagged frames {summary['flagged_frames']} (frames the checks doubt"
        + (f": {failures})" if failures else ")")
        + (f"; notes (not failures), in frames: {notes}" if notes else "")
        + ('; every flag is explained in docs/formats.md, "Frame flags"' if counts else ""),
        *([mismatch_line("track", summary["model_mismatch"], out)] if summary.get("model_mismatch") else []),
        f"track: results in {out} (q.csv, keypoints.trc, frames.csv, summary.json, run.json, body.urdf, "
        "calibration.toml)",
        result_next_lines(out, truth=take / "truth.trc"),  # last: cmd_track inserts before it
    ]
    return lines
