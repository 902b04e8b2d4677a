"""The ``tracker`` command (layer L8).

- ``main``: the entry point, ``tracker = "tracker.cli:main"``.
- ``parser``: the arguments.
- ``commands``: the sub-commands.

May import: everything below, and ``viz`` lazily (the extra "viz").
"""

from tracker.cli.main import OPTION_FLAGS, main

__all__ = ["OPTION_FLAGS", "main"]
