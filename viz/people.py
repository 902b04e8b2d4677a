"""Several people's results (``tracker track --max-people N``): every body in meshcat in its own
colour, and every person's contours on the take's images with the person's number.

The result folder holds ``people.json`` and one ``person_NN`` folder per person
(docs/formats.md, "Several people"); each folder is an ordinary result (``viz.result``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np

from tracker.camera.rig import Rig
from tracker.contours.extremal import extremal_contours
from tracker.errors import FormatError
from viz.overlay import draw_contours, line_width
from viz.result import ResultView, load_result

#: Per person (cycled), the colour of its visible contours (BGR) and of its meshcat body (RGB).
PERSON_BGR = ((0, 220, 255), (255, 160, 40), (80, 80, 255), (80, 220, 80), (220, 80, 220))


def person_rgb(number: int) -> tuple[float, float, float]:
    """The meshcat colour of person ``number``, RGB in [0, 1]."""
    b, g, r = PERSON_BGR[number % len(PERSON_BGR)]
    return (r / 255.0, g / 255.0, b / 255.0)


def is_people_result(result_dir: str | os.PathLike) -> bool:
    """True for a several-people result folder (it holds people.json)."""
    return (Path(result_dir) / "people.json").is_file()


def load_people(
    result_dir: str | os.PathLike, take: str | os.PathLike | None = None
) -> list[tuple[int, ResultView]]:
    """(person number, its ResultView) of every person people.json lists with a folder.

    Raises:
        FormatError: people.json is unreadable or names a folder that is not there.
    """
    root = Path(result_dir)
    try:
        record = json.loads((root / "people.json").read_text())
        entries = [(int(p["person"]), p.get("folder")) for p in record["people"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise FormatError(f"{root / 'people.json'}: not a people.json ({exc})") from None
    out = []
    for number, folder in entries:
        if folder is None:
            continue
        if not (root / folder).is_dir():
            raise FormatError(f"{root / 'people.json'}: person {number}'s folder {folder!r} is missing")
        out.append((number, load_result(root / folder, take)))
    if not out:
        raise FormatError(f"{root / 'people.json'}: no person was tracked")
    return out


def overlay_people(
    people: list[tuple[int, ResultView]],
    frame: int,
    rig: Rig,
    images: Mapping[str, np.ndarray],
    *,
    samples_per_line: int = 20,
    show_hidden: bool = False,
) -> dict[str, np.ndarray]:
    """Every person tracked in take frame ``frame`` drawn on each camera's image: its contours
    in its colour (``PERSON_BGR``) and its number above its contours' box.

    Args:
        people: ``load_people``.
        frame: the take frame.
        rig: the cameras (names key ``images``).
        images: ``{camera name: (H, W, 3) BGR or (H, W) grey uint8}``.
        samples_per_line: contour samples per generator line.
        show_hidden: draw the contours hidden by the person's own parts too (darker).

    Returns:
        ``{camera name: (H, W, 3) BGR}``.
    """
    out = {name: img for name, img in images.items()}
    for number, view in people:
        rows = np.flatnonzero(view.results.frames == frame)
        if not len(rows):
            continue
        colour = PERSON_BGR[number % len(PERSON_BGR)]
        contours = extremal_contours(
            view.body, view.q[rows[0]], rig, samples_per_line=samples_per_line, sliding=False
        )
        boxes = contours.bounding_boxes(len(rig))
        for name in out:
            j = rig.names.index(name)
            out[name] = draw_contours(out[name], contours, j, visible_bgr=colour,
                                      hidden_bgr=tuple(c // 2 for c in colour), show_hidden=show_hidden)  # fmt: skip
            x0, y0 = boxes[j][0], boxes[j][1]
            if np.isfinite(x0) and np.isfinite(y0):
                h = out[name].shape[0]
                scale, width = max(0.5, h / 400), max(1, line_width(h))
                org = (int(max(0, x0)), int(max(16 * scale, y0 - 4)))
                for c, w in (((0, 0, 0), width + 2), (colour, width)):  # dark rim: readable anywhere
                    cv2.putText(out[name], str(number), org, cv2.FONT_HERSHEY_SIMPLEX, scale, c, w, cv2.LINE_AA)
    return out


def people_viewer(people: list[tuple[int, ResultView]], rig: Rig | None, *, zmq_url: str | None = None):
    """A ``viz.viewer.Viewer`` of the cameras with every person's body, each in its colour,
    under ``tracker/person_NN``; the first person's body node is replaced."""
    import meshcat.geometry as mg

    from viz.viewer import ROOT, NormalMeshGeometry, Viewer, cone_mesh, rgb_to_hex

    viewer = Viewer(people[0][1].body, rig, zmq_url=zmq_url)
    viewer.vis[f"{ROOT}/body"].delete()
    for number, view in people:
        material = mg.MeshLambertMaterial(color=rgb_to_hex(person_rgb(number)))
        for cone in view.body.cones:
            v, n, f = cone_mesh(cone.shape)
            viewer.vis[f"{ROOT}/person_{number:02d}/{cone.name}"].set_object(
                NormalMeshGeometry(v, n, f), material
            )
    return viewer


def animate_people(viewer, people: list[tuple[int, ResultView]], fps: float, *, play: bool = True):
    """Send one meshcat animation of every person over the take frames any of them spans; a
    person is drawn (scaled to nothing) away in the frames it was not tracked."""
    import meshcat.animation as mc_animation

    from viz.viewer import ROOT, _transform

    first = min(int(v.results.frames[0]) for _, v in people)
    last = max(int(v.results.frames[-1]) for _, v in people)
    anim = mc_animation.Animation(default_framerate=float(fps))
    gone = np.diag([0.0, 0.0, 0.0, 1.0])
    for number, view in people:
        rows = {int(f): i for i, f in enumerate(view.results.frames)}
        names = [c.name for c in view.body.cones]
        for k, frame in enumerate(range(first, last + 1)):
            with anim.at_frame(viewer.vis, k) as key:
                if frame in rows:
                    R, t = view.body.cone_poses(view.q[rows[frame]])
                    transforms = [_transform(Ri, ti) for Ri, ti in zip(R, t, strict=True)]
                else:
                    transforms = [gone] * len(names)
                for name, T in zip(names, transforms, strict=True):
                    key[f"{ROOT}/person_{number:02d}/{name}"].set_transform(T)
    viewer.vis.set_animation(anim, play=play)
    return last - first + 1
