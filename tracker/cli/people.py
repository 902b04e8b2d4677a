"""``tracker track --max-people N`` with N > 1: several people, one result folder each
(``tracker.pipeline.people_take``)."""

from __future__ import annotations

import json
from pathlib import Path

from tracker.errors import TrackerError


def track_people_command(args, inits: list, options) -> int:
    """``tracker track --max-people N`` (N > 1) with the run's ``options``
    (``tracker.cli.commands._run_options``): ``tracker.pipeline.people_take``."""
    from tracker.body.body import Body
    from tracker.pipeline.people_outputs import PEOPLE_JSON
    from tracker.pipeline.people_take import track_people
    from tracker.util.progress import FrameProgress

    out = Path(args.out)
    for flag, given in (("--init-q", args.init_q), ("--resume", args.resume)):
        if given:
            raise TrackerError(
                f"track --max-people: {flag} is for one person (give one --init TRC per person)"
            )
    earlier = [p.name for p in out.glob("person_[0-9][0-9]") if p.is_dir()]
    if not args.force and ((out / PEOPLE_JSON).is_file() or earlier):
        held = PEOPLE_JSON if (out / PEOPLE_JSON).is_file() else ", ".join(sorted(earlier))
        raise TrackerError(
            f"{out} already holds a result ({held}): --force overwrites it, or give another --out"
        )
    record = track_people(
        args.take,
        out,
        init_trcs=inits,
        max_people=args.max_people,
        body=Body.from_urdf(args.body or args.urdf) if (args.body or args.urdf) else None,
        options=options,
        frames=args.frames,
        force=args.force,
        progress=FrameProgress("track", not args.quiet and not args.json),
    )
    if args.json:
        print(json.dumps(record, indent=2))
        return 0
    for p in record["people"]:
        spans = ", ".join(f"{a}-{b}" for a, b in p["spans"]) or "never seen in enough views"
        where = f"-> {out / p['folder']}" if p["folder"] else ""
        print(f"track: person {p['person']}: {p['frames']} frames ({spans}) {where}".rstrip())
    print(f"track: wrote {out / PEOPLE_JSON}")
    return 0
