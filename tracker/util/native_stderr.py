"""Native libraries' messages on file descriptor 2 kept off the terminal, safely across threads.

C++ libraries (MediaPipe's absl / glog logging, TFLite) write straight to file descriptor 2,
which Python's warnings and logging settings cannot reach. ``silenced()`` points fd 2 at
/dev/null for the duration of a block.

There is one fd 2 per process, so the silencing is process-wide: the first block to enter saves
fd 2 and the last to leave puts it back (a count under one lock). A save and restore per block
is not enough when blocks overlap in several threads: thread A saves the terminal, B saves A's
/dev/null, A restores the terminal, B restores /dev/null, and stderr stays silent for the rest
of the run (no progress bar, no warnings).

While any block runs, Python's own writes to stderr (from any thread) are silenced too: keep the
blocks short (a model's start-up, its first inferences).
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

_lock = threading.Lock()
_depth = 0  # blocks inside silenced(), all threads together
_saved: int | None = None  # a duplicate of fd 2 as it was before the outermost block


@contextmanager
def silenced() -> Iterator[None]:
    """File descriptor 2 sent to /dev/null while the block runs (nested and concurrent blocks
    included); restored by the last block to leave, even on error. Without a real fd 2 (closed),
    nothing is silenced."""
    if not _enter():
        yield
        return
    try:
        yield
    finally:
        _leave()


def depth() -> int:
    """How many blocks are silencing fd 2 now (0: it is the process's own stderr)."""
    return _depth


def _enter() -> bool:
    global _depth, _saved
    with _lock:
        if _depth == 0:
            try:
                sys.stderr.flush()  # what Python wrote before the block still reaches the terminal
            except (AttributeError, OSError, ValueError):
                pass
            try:
                saved = os.dup(2)
            except OSError:
                return False
            devnull = os.open(os.devnull, os.O_WRONLY)
            try:
                os.dup2(devnull, 2)
            finally:
                os.close(devnull)
            _saved = saved
        _depth += 1
        return True


def _leave() -> None:
    global _depth, _saved
    with _lock:
        _depth -= 1
        if _depth == 0 and _saved is not None:
            os.dup2(_saved, 2)
            os.close(_saved)
            _saved = None
