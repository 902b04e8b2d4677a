"""Leaf helpers that know no tracker concept (layer L0).

- ``atomic``: files written whole or not at all (write to a temporary, then rename).
- ``progress``: the command line's progress bar.
- ``threads``: thread pools and OpenCV's own thread count.
- ``sizes``: image sizes, parsed from ``WIDTHxHEIGHT`` and checked.
- ``native_stderr``: native libraries' messages on file descriptor 2 silenced, process-wide
  (safe across threads).

May import: the standard library, third-party packages and ``tracker.errors``; nothing else of
the package.
"""
