"""Several people's results: each person's contours in its colour with its number, every body
in the meshcat page."""

from __future__ import annotations

import numpy as np
import pytest

from tests.viz.test_viz_viewer import page_commands
from tracker.cli import main
from tracker.io.take import open_take
from tracker.pipeline.options import RunOptions
from tracker.pipeline.people_take import track_people
from tracker.synth.people import synthesise_people_take
from viz.people import PERSON_BGR, load_people, overlay_people

FRAMES = 3


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    """Two people side by side, 3 frames, 3 cameras at 200 x 150, tracked together."""
    root = tmp_path_factory.mktemp("people_viz")
    take = root / "take"
    synthesise_people_take(["walk", "kick"], take, [(-0.3, 0.5, 0.0), (0.2, -0.5, 146.0)], cameras=3,
                           size=(200, 150), frames=FRAMES)  # fmt: skip
    trcs = [take / "people" / f"person_{k:02d}" / "truth.trc" for k in range(2)]
    options = RunOptions(calibrate="off", workers=1, init_up="z")
    track_people(take, root / "out", init_trcs=trcs, max_people=2, options=options)
    return take, root / "out"


def test_overlay_draws_each_person_in_its_colour(result):
    take, out = result
    people = load_people(out)
    assert [n for n, _ in people] == [0, 1]
    rig = people[0][1].rig
    with open_take(take) as opened:
        images = {name: opened.frames.read_camera(name, 1) for name in rig.names}
    drawn = overlay_people(people, 1, rig, images)
    for number in (0, 1):
        colour = np.array(PERSON_BGR[number], int)

        def near(img):  # anti-aliased lines: within 30 grey levels of the colour in every channel
            return int(np.count_nonzero(np.abs(img.astype(int) - colour).max(axis=2) < 30))

        # every camera shows the person's own colour (its contours and number), absent before
        counts, before = [near(drawn[n]) for n in rig.names], [near(images[n]) for n in rig.names]
        assert min(counts) > 30 and max(before) < 5, (number, counts, before)


def test_view_html_holds_every_body_and_overlay_sheet_is_written(result, tmp_path):
    _, out = result
    assert main(["view", str(out), "--html", str(tmp_path / "v.html")]) == 0
    commands = page_commands((tmp_path / "v.html").read_text())
    objects = {c["path"]: c for c in commands if c["type"] == "set_object"}
    colours = set()
    for number in (0, 1):
        torso = objects[f"/meshcat/tracker/person_{number:02d}/torso"]
        colours.add(torso["object"]["materials"][0]["color"])
    assert len(colours) == 2  # each body in its own colour
    assert not any(p.startswith("/meshcat/tracker/body/") for p in objects)
    (animation,) = [c for c in commands if c["type"] == "set_animation"]
    clips = {a["path"] for a in animation["animations"]}
    assert {"/meshcat/tracker/person_00/torso", "/meshcat/tracker/person_01/torso"} <= clips
    assert main(["overlay", str(out), "--sheet", str(tmp_path / "s.png"), "--frame", "2"]) == 0
    assert (tmp_path / "s.png").stat().st_size > 1000
