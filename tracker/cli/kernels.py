"""The compiled kernels' one-time compilation, as the ``tracker`` command reports it.

The kernels (Numba, ``cache=True``: tracker/contours/kernel.py, silhouette_kernel.py,
tracker/fit/residual_kernel.py, tracker/evidence/edt_kernel.py, segment_kernel.py, sampling.py)
compile on their first call when Numba's disk cache holds no version of them for this source,
this Numba and this CPU: after an install, after an update of a kernel, on another machine. On
the project's 2-core machine that is ~20 s of a tracking run's first frames; every later process
loads the cache in well under a second (docs/results.md, "Compile times"). Compiled code is
specific to the CPU and to the Numba version, so it cannot ship with the package; what this
module does is say when it happens (``compile_note``), once, and make sure the cache is kept.

Numba caches in ``__pycache__`` beside the modules when that folder is writable, else in the
user's cache folder (``~/.cache/numba``); with neither (a read-only install and a read-only
home) it refuses to import a cached kernel at all, so ``ensure_cache_dir`` then points
``NUMBA_CACHE_DIR`` at a per-user temporary folder. ``NUMBA_CACHE_DIR`` set by the user wins.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
from pathlib import Path

#: Commands that compile the kernels in this process, and the seconds it takes on the project's
#: 2-core machine at load ~1 (cold NUMBA_CACHE_DIR, 160x120 take; docs/results.md): a
#: tracking run compiles the contour pass, its normal-equation blocks, the residual, the
#: distance maps and the silhouette kernels; an overlay the contour pass only.
COMPILE_S = {"track": 20, "demo": 20, "calibrate": 25, "overlay": 10}

#: The kernel whose cache tells a cold one (``is_cold``): the contour pass, the largest and
#: the first that every tracking command compiles.
PROBE = ("tracker.contours.kernel", "contour_pass")


def _writable(folder: Path) -> bool:
    """Numba's own test (``_CacheLocator.ensure_cache_path``): the folder can be made and a
    file created in it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def _package_cache() -> Path:
    """The in-tree cache folder of the probe kernel (``tracker/contours/__pycache__``)."""
    return Path(__file__).resolve().parents[1] / "contours" / "__pycache__"


def _user_cache() -> Path:
    """Numba's user-wide cache folder (its ``UserWideCacheLocator``)."""
    try:
        from numba.misc.appdirs import AppDirs

        return Path(AppDirs(appname="numba", appauthor=False).user_cache_dir)
    except ImportError:  # pragma: no cover - numba is a dependency
        return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "numba"


def fallback_cache_dir(environ, package: Path, user: Path) -> Path | None:
    """The folder ``NUMBA_CACHE_DIR`` must be set to, or None when Numba finds a writable one
    itself (``environ`` has NUMBA_CACHE_DIR, or ``package`` or ``user`` is writable)."""
    if environ.get("NUMBA_CACHE_DIR") or _writable(package) or _writable(user):
        return None
    uid = os.getuid() if hasattr(os, "getuid") else os.environ.get("USERNAME", "user")
    return Path(tempfile.gettempdir()) / f"tracker-numba-cache-{uid}"


#: Set by ``ensure_cache_dir`` when it chose the cache folder, for ``compile_note`` to say why.
_chosen: list[str] = []


def ensure_cache_dir() -> None:
    """Point ``NUMBA_CACHE_DIR`` at a per-user temporary folder when neither the package's
    ``__pycache__`` nor the user's cache folder is writable (else Numba would refuse to import
    the kernels); a no-op otherwise. Before the kernels are imported."""
    package, user = _package_cache(), _user_cache()
    folder = fallback_cache_dir(os.environ, package, user)
    if folder is None:
        return
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    if "numba" in sys.modules:  # numba read its settings when imported (by _user_cache)
        from numba.core import config

        config.reload_config()
    _chosen[:] = [f"{folder} (a temporary folder: {package.parent.parent} and {user} are read-only; "
                  "set NUMBA_CACHE_DIR to keep the compiled kernels elsewhere)"]  # fmt: skip


def cache_location() -> str:
    """Where Numba keeps the compiled kernels, in words (Numba's order of locators)."""
    if _chosen and os.environ.get("NUMBA_CACHE_DIR"):
        return _chosen[0]
    if os.environ.get("NUMBA_CACHE_DIR"):
        return f"{os.environ['NUMBA_CACHE_DIR']} (NUMBA_CACHE_DIR)"
    package = _package_cache()
    if _writable(package):
        return f"the __pycache__ folders of {package.parent.parent}"
    return f"{_user_cache()} (the package folder is read-only)"


def is_cold() -> bool | None:
    """True when the probe kernel has no cached version for this source, Numba and CPU (the
    next tracking process compiles), False when it has one, None when it cannot tell (another
    Numba's internals). Imports the kernel (and Numba): ~1 s, paid by any tracking run anyway."""
    try:
        import importlib

        kernel = getattr(importlib.import_module(PROBE[0]), PROBE[1])
        cache = kernel._cache
        codegen = kernel.targetctx.codegen()
        index = cache._cache_file._load_index()
        return not any(cache._index_key(key[0], codegen) == key for key in index)
    except Exception:  # numba's private API changed: say nothing rather than something wrong
        return None


def _listener(line: str):
    """A ``numba:compile`` listener that prints ``line`` on stderr at the first compilation
    (of any thread: the evidence threads compile theirs)."""
    from numba.core import event

    class CompileNote(event.Listener):
        def __init__(self):
            self.said = False
            self._lock = threading.Lock()

        def on_start(self, ev) -> None:
            with self._lock:
                if self.said:
                    return
                self.said = True
            print(line, file=sys.stderr, flush=True)

        def on_end(self, ev) -> None:
            pass

    return CompileNote()


def compile_line(command: str) -> str:
    """The one line said when ``command`` compiles the kernels."""
    seconds = COMPILE_S.get(command, 20)
    return (f"{command}: compiling the kernels (first run only, ~{seconds} s on a 2-core machine; "
            f"cached in {cache_location()})")  # fmt: skip


def batch_compile_line(scheduler: str | None) -> str | None:
    """``tracker batch``'s line when its LocalCluster's workers will compile the kernels (a cold
    cache on this machine); None with a warm cache, or with another cluster (its machines have
    their own caches)."""
    if scheduler is not None or not is_cold():
        return None
    return (f"batch: the workers compile the kernels on their first take (first run only, "
            f"~{COMPILE_S['track']} s each on a 2-core machine; cached in {cache_location()})")  # fmt: skip


class compile_note:
    """While active, the first kernel compilation of this process prints ``compile_line``
    once on stderr (Numba's ``numba:compile`` event fires on a cache miss only, so a warm cache
    says nothing). A context manager; nothing is printed when Numba's event API is missing."""

    def __init__(self, command: str):
        self.command = command
        self._listener = None

    def __enter__(self):
        try:
            from numba.core import event

            listener = _listener(compile_line(self.command))
            event.register("numba:compile", listener)
            self._listener = listener
        except (ImportError, AttributeError, TypeError):  # pragma: no cover - another Numba
            self._listener = None
        return self

    @property
    def said(self) -> bool:
        return bool(self._listener and self._listener.said)

    def __exit__(self, *exc) -> None:
        if self._listener is not None:
            from numba.core import event

            event.unregister("numba:compile", self._listener)
        self._listener = None
