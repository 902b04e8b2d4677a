"""The result folder of several people (``tracker.pipeline.people_take``): one person_NN folder
per person (a single-person result folder, with the exports), the Pose2Sim-named TRCs and
people.json (docs/formats.md, "Several people")."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from tracker.camera.rig import Rig
from tracker.errors import TrackerError
from tracker.io.results import ResultWriter
from tracker.pipeline.options import RunOptions, options_dict
from tracker.track.record import summarise

#: The exports written into every person's folder (``tracker.io.export.FORMATS``).
PERSON_EXPORTS = ("trc", "c3d", "mot", "bvh", "osim")
PEOPLE_JSON = "people.json"


def person_folder(number: int) -> str:
    """The folder name of person ``number`` (0-based): person_00, person_01, ..."""
    return f"person_{number:02d}"


def clear_people(out_dir: Path) -> None:
    """Remove what a several-people run writes: people.json, the Pose2Sim-named TRCs and the
    person_NN folders."""
    (out_dir / PEOPLE_JSON).unlink(missing_ok=True)
    for trc in out_dir.glob("*_P[0-9]*_[0-9]*-[0-9]*.trc"):  # the Pose2Sim-named copies
        trc.unlink()
    for folder in out_dir.glob("person_[0-9][0-9]"):
        if folder.is_dir() and not folder.is_symlink():
            shutil.rmtree(folder)


def person_writer(out_dir: Path, p, rig: Rig, options: RunOptions, rate: float) -> ResultWriter:
    folder = out_dir / person_folder(p.number)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "body.urdf").write_text(p.body.description.xml)
    rig.save(folder / "calibration.toml")
    record = {"options": options_dict(options), "rate": rate, "person": p.number, "start": p.source,
              "init": None if p.trc_path is None else str(p.trc_path)}  # fmt: skip
    (folder / "run.json").write_text(json.dumps(record, indent=2))
    return ResultWriter(folder, p.body.joint_names, p.body.keypoint_names, rate)


def write_people(persons, out_dir, take_path, rig, n_total, wall, options, people_options) -> dict:
    from tracker.io.export import export_result

    entries = []
    for p in persons:
        entry = {"person": p.number, "folder": person_folder(p.number) if p.spans else None,
                 "start": p.source, "init": None if p.trc_path is None else str(p.trc_path), "frames": sum(b - a + 1 for a, b in p.spans),
                 "spans": p.spans, "views": p.views}  # fmt: skip
        if p.spans:
            folder = out_dir / person_folder(p.number)
            summary = summarise(p.outcomes, wall)
            summary.update({"take": str(take_path), "cameras": list(rig.names), "person": p.number})
            p.writer.write_summary(summary)  # closed files; summary.json is written atomically
            for fmt in PERSON_EXPORTS:
                try:
                    export_result(folder, fmt)
                except TrackerError as exc:  # an export the installation lacks: said, not fatal
                    entry.setdefault("exports_failed", {})[fmt] = str(exc)
            # Pose2Sim's multi-person name (its pose-3d/<take>_P<n>_<first>-<last>.trc)
            pose2sim = f"{Path(take_path).name}_P{p.number}_{p.spans[0][0]}-{p.spans[-1][1]}.trc"
            if (folder / "markers.trc").is_file():
                shutil.copyfile(folder / "markers.trc", out_dir / pose2sim)
                entry["pose2sim_trc"] = pose2sim
            rms = [o.fit.rms_px for o in p.outcomes if o.fit is not None]
            entry["association"] = {
                "start_cover": [round(c, 4) for c in p.cover],
                "triangulation_error_px": [round(e, 3) for e in p.errors_px],
                "median_rms_px": round(float(np.median(rms)), 4) if rms else None,
                "gap_root_jump_m": [round(j, 4) for j in p.jumps_m],
            }
        entries.append(entry)
    person_frames = sum(e["frames"] for e in entries)
    record = {"format": "tracker-people", "version": 1, "take": str(take_path), "frames": n_total,
              "cameras": list(rig.names), "min_views": people_options.min_views, "loop_s": round(wall, 3),
              "person_frames_per_s": round(person_frames / wall, 3) if wall > 0 else None,
              "people": entries}  # fmt: skip
    (out_dir / PEOPLE_JSON).write_text(json.dumps(record, indent=2) + "\n")
    return record
