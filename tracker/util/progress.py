"""Progress bars (tqdm) on stderr, shown only when stderr is a terminal: a pipe or a log file
gets no carriage-return clutter."""

from __future__ import annotations

import sys


def progress_bar(label: str, total: int, enabled: bool = True, unit: str = "frame"):
    """A ``tqdm`` bar of ``total`` steps, disabled unless ``enabled`` and stderr is a terminal."""
    from tqdm import tqdm

    return tqdm(
        total=total,
        desc=label,
        unit=unit,
        file=sys.stderr,
        disable=not (enabled and sys.stderr.isatty()),
        dynamic_ncols=True,
    )


class FrameProgress:
    """A ``(done, total)`` progress callback drawing a bar (for ``synthesise_take``)."""

    def __init__(self, label: str, enabled: bool = True):
        self.label = label
        self.enabled = enabled
        self._bar = None

    def __call__(self, done: int, total: int) -> None:
        if self._bar is None:
            self._bar = progress_bar(self.label, total, self.enabled)
        self._bar.update(done - self._bar.n)
        if done >= total:
            self._bar.close()
