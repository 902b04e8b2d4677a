"""``tracker view`` and ``tracker overlay`` (registered by tracker.cli.parser when viz imports).

    tracker view result/                         live meshcat viewer; prints its URL
    tracker view result/ --html out.html         one self-contained page, nothing opened
    tracker overlay result/ --camera cam0 --out overlay.mp4
    tracker overlay result/ --frame 12 --sheet sheet.png   (each view cut around the body, a legend)

Only this module's functions run on those commands: meshcat and matplotlib are imported there.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import time
from pathlib import Path

from tracker.errors import OptionError, TrackerError
from tracker.util.sizes import parse_size

VIDEO_EXTENSIONS = (".mp4", ".m4v", ".mov", ".avi")
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp")


def add_commands(subparsers) -> None:
    """Add ``view`` and ``overlay`` to the ``tracker`` command's subparsers."""
    s = subparsers.add_parser("view", help="show a result in meshcat (live, or as one HTML page)")
    s.add_argument("result", help="result folder")
    s.add_argument("--html", default=None, help="write a self-contained HTML page instead of serving")
    s.add_argument(
        "--take", default=None, help="take folder for the ground-truth ghost (default: summary.json)"
    )
    s.add_argument("--no-truth", dest="truth", action="store_false", help="no ghost of the ground truth")
    s.add_argument("--fps", type=float, default=None, help="playback rate (default: the run's rate)")
    s.add_argument("--open", action="store_true", help="open the live viewer in a browser")
    s.add_argument("--zmq-url", default=None, help="use a running meshcat server instead of starting one")
    s.set_defaults(func=cmd_view)

    s = subparsers.add_parser("overlay", help="draw the tracked contours on the take's images")
    s.add_argument("result", help="result folder")
    s.add_argument("--take", default=None, help="take folder (default: summary.json's take)")
    s.add_argument("--camera", default=None, help="camera name (video: default all cameras tiled)")
    s.add_argument(
        "--out", default=None, help="video (.mp4, .avi) of the tracked frames, or an image of --frame"
    )
    s.add_argument("--frame", type=int, default=None, help="take frame for --sheet or an image --out")
    s.add_argument("--sheet", default=None, help="contact sheet PNG of every camera at --frame")
    s.add_argument("--frames", default=None, help="video frames A:B (take frame numbers, B excluded)")
    s.add_argument("--no-hidden", dest="hidden", action="store_false", help="draw visible contours only")
    s.add_argument(
        "--samples", type=int, default=20, help="contour samples per generator line, >= 1 (default 20)"
    )
    s.add_argument("--crop", type=parse_size, default=None,
                   help="cut each view around the body, tile size WxH (default for --sheet and an image "
                        "--out: around the body, at most 600 rows, 0.6 as wide; videos: whole frames)")  # fmt: skip
    s.add_argument("--full-frame", action="store_true",
                   help="draw the whole frames on a --sheet or an image --out (no crop)")  # fmt: skip
    s.set_defaults(func=cmd_overlay)


# --- view --------------------------------------------------------------------------------------


def cmd_view(args) -> int:
    from viz.people import is_people_result
    from viz.result import load_result

    if is_people_result(args.result):
        return _view_people(args)

    try:
        from viz.viewer import Viewer
    except ImportError as exc:
        raise TrackerError(str(exc)) from None
    view = load_result(args.result, args.take)
    truth = view.truth() if args.truth else None
    fps = args.fps if args.fps is not None else view.rate
    if fps <= 0:
        raise TrackerError(f"view: --fps must be positive, got {fps}")
    with _terminate_as_interrupt():
        viewer = Viewer(view.body, view.rig, zmq_url=args.zmq_url, truth_body=truth[1] if truth else None)
        try:
            viewer.animate(view.q, fps=fps, truth=truth[0] if truth else None, play=args.html is None)
            ghost = " with the ground truth as a green ghost" if truth else ""
            if args.html:
                path = viewer.save_html(args.html)
                print(f"wrote {path} ({len(view.q)} frames at {fps:g} fps{ghost})")
                return 0
            return _serve(viewer, f"{len(view.q)} frames at {fps:g} fps{ghost}", args.open)
        finally:
            viewer.close()


def _serve(viewer, what: str, open_browser: bool) -> int:
    """Keep a live meshcat viewer up until Ctrl-C (or SIGTERM), saying where and ``what``."""
    try:
        print(f"meshcat viewer: {viewer.url}  ({what})\npress Ctrl-C to stop")
        sys.stdout.flush()
        if open_browser:
            viewer.vis.open()
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        print("stopped")
    return 0


def _stop(signum, frame) -> None:
    raise KeyboardInterrupt


@contextlib.contextmanager
def _terminate_as_interrupt():
    """SIGTERM and SIGHUP raise KeyboardInterrupt inside the block, so that the ``finally`` that
    stops the meshcat server runs (the server has its own session and outlives a killed parent)."""
    previous = {}
    for name in ("SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is not None:
            previous[sig] = signal.signal(sig, _stop)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


# --- overlay -----------------------------------------------------------------------------------


def _frame_range(text: str | None, tracked) -> list[int]:
    frames = [int(f) for f in tracked]
    if text is None:
        return frames
    try:
        a, b = text.split(":")
        lo = int(a) if a else min(frames)
        hi = int(b) if b else max(frames) + 1
    except ValueError:
        raise TrackerError(f"overlay: --frames must look like A:B, got {text!r}") from None
    picked = [f for f in frames if lo <= f < hi]
    if not picked:
        raise TrackerError(
            f"overlay: --frames {text} selects no tracked frame (tracked {min(frames)}-{max(frames)})"
        )
    return picked


def cmd_overlay(args) -> int:
    from tracker.io.take import open_take
    from viz.overlay import (
        HIDDEN_BGR,
        LEGEND,
        add_legend,
        contact_sheet,
        label_image,
        overlay_images,
        write_video,
    )
    from viz.result import load_result

    if args.sheet is None and args.out is None:
        raise TrackerError("overlay: give --out FILE (video or image) or --sheet PNG")
    from viz.people import is_people_result

    if is_people_result(args.result):
        return _overlay_people(args)
    if args.samples < 1:  # 0 would draw no contour at all
        raise OptionError("--samples", "an integer >= 1 (contour samples per generator line)", args.samples)
    view = load_result(args.result, args.take)
    take = view.require_take()
    rig = view.rig
    if args.camera is not None and args.camera not in rig.names:
        raise TrackerError(f"overlay: no camera {args.camera!r}; cameras: {', '.join(rig.names)}")
    if args.full_frame and args.crop is not None:
        raise TrackerError("overlay: give --crop WxH or --full-frame, not both")
    # the result's cameras (its calibration.toml) under the names the run found them
    try:
        cameras = rig.names if len(rig) >= 2 else None
        frames = open_take(take, cameras=cameras, camera_map=_run_camera_map(view.path)).frames
    except OptionError as exc:
        raise TrackerError(
            f"overlay: the result's cameras ({', '.join(rig.names)}) do not match the take {take}: {exc}"
        ) from None
    options = dict(samples_per_line=args.samples, show_hidden=args.hidden)
    # a picture (sheet, image) is cut around the body by default: whole HD frames make a sheet
    # of several thousand pixels whose 1-px lines vanish when it is shown scaled down
    picture_crop = args.crop if args.crop is not None else (None if args.full_frame else "auto")
    entries = [e for e in LEGEND if args.hidden or e[1] != HIDDEN_BGR]
    try:

        def drawn(frame: int, cameras, crop) -> dict:
            row = view.row_of_frame(frame)
            images = {name: frames.read_camera(name, frame) for name in cameras}
            out = overlay_images(view.body, view.q[row], rig, images, crop=crop, **options)
            return {name: label_image(img, f"{name}  frame {frame}") for name, img in out.items()}

        first = int(view.results.frames[0])
        if args.sheet is not None:
            frame = first if args.frame is None else args.frame
            sheet = add_legend(contact_sheet(drawn(frame, rig.names, picture_crop), labels=[]), entries)
            _write_image(args.sheet, sheet)
            print(f"wrote {args.sheet} ({len(rig)} cameras, frame {frame})")
        if args.out is not None:
            out = Path(args.out)
            cameras = [args.camera] if args.camera else list(rig.names)
            if out.suffix.lower() in IMAGE_EXTENSIONS:
                frame = first if args.frame is None else args.frame
                images = drawn(frame, cameras, picture_crop)
                picture = images[cameras[0]] if len(cameras) == 1 else contact_sheet(images, labels=[])
                _write_image(out, add_legend(picture, entries))
                print(f"wrote {out} (frame {frame})")
            elif out.suffix.lower() in VIDEO_EXTENSIONS:
                picked = _frame_range(args.frames, view.results.frames)

                def video_frames():
                    for f in picked:
                        images = drawn(f, cameras, args.crop)
                        yield images[cameras[0]] if len(cameras) == 1 else contact_sheet(images, labels=[])

                n = write_video(out, video_frames(), fps=view.rate)
                print(f"wrote {out} ({n} frames, {', '.join(cameras)})")
            else:
                raise TrackerError(
                    f"overlay: --out must end in one of {', '.join(VIDEO_EXTENSIONS + IMAGE_EXTENSIONS)}, got {out.name}"
                )
    finally:
        frames.close()
    return 0


def _view_people(args) -> int:
    """``tracker view`` of a several-people result: every body, each in its colour."""
    from viz.people import animate_people, load_people, people_viewer

    people = load_people(args.result, args.take)
    first = people[0][1]
    fps = args.fps if args.fps is not None else first.rate
    if fps <= 0:
        raise TrackerError(f"view: --fps must be positive, got {fps}")
    with _terminate_as_interrupt():
        try:
            viewer = people_viewer(people, first.rig, zmq_url=args.zmq_url)
        except ImportError as exc:
            raise TrackerError(str(exc)) from None
        try:
            n = animate_people(viewer, people, fps, play=args.html is None)
            what = f"{len(people)} people, {n} frames at {fps:g} fps"
            if args.html:
                print(f"wrote {viewer.save_html(args.html)} ({what})")
                return 0
            return _serve(viewer, what, args.open)
        finally:
            viewer.close()


def _overlay_people(args) -> int:
    """``tracker overlay`` of a several-people result: a sheet or an image of one frame."""
    from tracker.io.take import open_take
    from viz.overlay import contact_sheet, label_image
    from viz.people import load_people, overlay_people

    people = load_people(args.result, args.take)
    first = people[0][1]
    take, rig = first.require_take(), first.rig
    frame = args.frame if args.frame is not None else min(int(v.results.frames[0]) for _, v in people)
    cameras = [args.camera] if args.camera else list(rig.names)
    if args.camera is not None and args.camera not in rig.names:
        raise TrackerError(f"overlay: no camera {args.camera!r}; cameras: {', '.join(rig.names)}")
    with open_take(take, cameras=list(rig.names)) as opened:
        images = {name: opened.frames.read_camera(name, frame) for name in cameras}
    drawn = overlay_people(people, frame, rig, images, samples_per_line=args.samples, show_hidden=args.hidden)
    drawn = {name: label_image(img, f"{name}  frame {frame}") for name, img in drawn.items()}
    picture = drawn[cameras[0]] if len(cameras) == 1 else contact_sheet(drawn, labels=[])
    for path in (args.sheet, args.out):
        if path is None:
            continue
        if Path(path).suffix.lower() not in IMAGE_EXTENSIONS:
            raise TrackerError(f"overlay: several people are drawn on one frame's image ({', '.join(IMAGE_EXTENSIONS)}), "
                               f"got {Path(path).name}")  # fmt: skip
        _write_image(path, picture)
        print(f"wrote {path} ({len(people)} people, frame {frame})")
    return 0


def _run_camera_map(result: Path):
    """The ``--camera-map`` the run was given (run.json's options), or None."""
    import json

    try:
        pairs = json.loads((Path(result) / "run.json").read_text())["options"].get("camera_map")
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    return [tuple(p) for p in pairs] if pairs else None


def _write_image(path, image) -> None:
    import cv2

    path = Path(path)
    if path.suffix.lower() not in IMAGE_EXTENSIONS:
        raise TrackerError(
            f"overlay: image file must end in one of {', '.join(IMAGE_EXTENSIONS)}, got {path.name}"
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image):
        raise TrackerError(f"{path}: OpenCV could not write the image")


def main(argv: list[str] | None = None) -> int:
    """Run ``view`` / ``overlay`` on their own (``python -m viz.cli``), as tracker.cli does."""
    parser = argparse.ArgumentParser(prog="viz")
    add_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except TrackerError as exc:
        print(f"viz {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
