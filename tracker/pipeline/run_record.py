"""run.json across ``--resume``: the options in force, and those each resume replaced.

A fresh run writes run.json with its options (``tracker.pipeline.track_take``). A resume that
tracks frames updates ``options`` to the ones now in force and appends to ``resumed`` what
they replaced, so that run.json always says how the last frames were tracked and keeps how the
first ones were::

    {"options": {... in force from the last resume on ...},
     "silhouettes": "masks", "rate": 30.0, "rate_source": "take.json",
     "resumed": [{"at_frame": 37, "options_before": {...}, "changed": ["tracker.solver.max_iter"]}]}

``at_frame``: the first frame that resume tracked (frames before it came from the run before);
``options_before``: run.json's ``options`` until then (null when the folder had no run.json);
``changed``: the option fields that differ (dotted paths, sorted; empty when none does).
"""

from __future__ import annotations

import json
from pathlib import Path

from tracker.pipeline.options import RunOptions, options_dict
from tracker.util.atomic import write_text_atomic


def changed_options(before, now, prefix: str = "") -> list[str]:
    """The dotted paths of the fields that differ between two ``options_dict`` values."""
    if isinstance(before, dict) and isinstance(now, dict):
        keys = sorted(set(before) | set(now))
        return [k for key in keys for k in changed_options(before.get(key), now.get(key), f"{prefix}{key}.")]
    return [] if before == now else [prefix.rstrip(".")]


def record_resume(out_dir: Path, options: RunOptions, at_frame: int) -> dict:
    """Update ``out_dir/run.json`` for a resume that tracks from ``at_frame`` with ``options``
    (see the module); written atomically. Returns the new record."""
    meta = Path(out_dir) / "run.json"
    record = json.loads(meta.read_text()) if meta.is_file() else {}
    before, now = record.get("options"), options_dict(options)
    record["options"] = now
    record.setdefault("resumed", []).append(
        {"at_frame": int(at_frame), "options_before": before, "changed": changed_options(before or {}, now)}
    )
    write_text_atomic(meta, json.dumps(record, indent=2))
    return record
