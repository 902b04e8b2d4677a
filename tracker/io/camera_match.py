"""Which frame folder of a take holds which calibrated camera (:func:`match_camera_folders`).

A camera's frames are ``images/<name>/`` or ``videos/<name>.<ext>`` under its calibration
name. Pose2Sim's calibrations name the cameras after the intrinsics' image folders
(``int_cam01_img``) while the take's videos are ``cam01.mp4``: such names are matched by their
camera number (:func:`camera_number`), and ``--camera-map CALIB=FOLDER,...``
(:func:`parse_camera_map`) names the others. The run keeps the calibration's names
everywhere (frames.csv, keypoints2d.csv, ``--cameras``); only the frames are looked up under
the matched folder's name.

The rule, chosen to be safe rather than clever:

1. ``--camera-map`` pairs first (each calibration camera and each folder at most once);
2. a calibration camera with a folder of its own name keeps it;
3. the others are matched by number: a name's number is its one group of digits when every
   other part of it is a decoration word (:data:`DECORATIONS`: ``int``, ``ext``, ``cam``,
   ``camera``, ``img``, ``imgs``, ``video``, ...) or a separator (``_``, ``-``, ``.``, space):
   ``int_cam01_img``, ``cam01``, ``cam1``, ``Camera 1`` are all camera 1; ``gopro1``,
   ``cam1_2`` and ``left`` have no number. A calibration camera is matched to the one
   remaining folder of its number; two calibration cameras, or two folders, of the same
   number are ambiguous and refused (:class:`CameraMatchError` names them all).

A camera left without a folder is reported by ``tracker.io.frames.TakeFrames`` (``MissingCameraFrames``).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

from tracker.errors import FormatError, OptionError

#: Words that decorate a camera's number in the names rigs give their cameras (Pose2Sim's
#: ``int_cam01_img`` / ``ext_cam01_img`` calibration names, ``cam01`` video names, ``cam01_json``).
DECORATIONS = frozenset(
    {"int", "ext", "cam", "cams", "camera", "cameras", "img", "imgs", "image", "images", "video",
     "videos", "vid", "view", "json"}
)  # fmt: skip

_NAME_PARTS = re.compile(r"[a-z]+|[0-9]+|[_\-. ]+")


class CameraMatchError(FormatError):
    """The calibration's cameras and the take's frame folders cannot be matched by number
    without guessing (two of one number); the message names the cameras and folders."""


def camera_number(name: str) -> int | None:
    """The camera number of a decorated camera name (module docstring), or None.

    >>> camera_number("int_cam01_img"), camera_number("cam1"), camera_number("gopro1")
    (1, 1, None)
    """
    text = str(name).lower()
    parts = _NAME_PARTS.findall(text)
    if "".join(parts) != text:  # a character that is neither a letter, a digit nor a separator
        return None
    digits = [p for p in parts if p.isdigit()]
    words = [p for p in parts if p.isalpha()]
    if len(digits) != 1 or not all(w in DECORATIONS for w in words):
        return None
    return int(digits[0])


def parse_camera_map(text: str) -> tuple[tuple[str, str], ...]:
    """``--camera-map``: ``CALIB=FOLDER`` pairs separated by commas, or the path of a text file
    holding them (one or more per line; blank lines and ``#`` comments ignored).

    Raises:
        OptionError: a pair without ``=`` or with an empty side, or a file that cannot be read.
    """
    source = text
    if "=" not in text:
        path = Path(text)
        try:
            source = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise OptionError(
                "--camera-map", "CALIB=FOLDER pairs separated by commas, or a file of them",
                f"{text} ({exc.strerror or exc})",
            ) from None  # fmt: skip
        source = "\n".join(line.split("#", 1)[0] for line in source.splitlines())
    pairs = []
    for item in re.split(r"[,\n]", source):
        item = item.strip()
        if not item:
            continue
        calib, sep, folder = (s.strip() for s in item.partition("="))
        if not sep or not calib or not folder:
            raise OptionError("--camera-map", "CALIB=FOLDER pairs separated by commas", item)
        pairs.append((calib, folder))
    if not pairs:
        raise OptionError("--camera-map", "at least one CALIB=FOLDER pair", text)
    return tuple(pairs)


def match_camera_folders(
    calibration: Sequence[str],
    folders: Iterable[str],
    given: Mapping[str, str] | Iterable[tuple[str, str]] | None = None,
    where: str | Path = "take",
) -> tuple[dict[str, str], dict[str, str]]:
    """The frame folder of each calibrated camera whose folder is not of its own name.

    Args:
        calibration: the calibration's camera names, in its order.
        folders: the names the take has frames under (``images/<name>/``, ``videos/<name>.*``).
        given: ``--camera-map``: calibration name -> folder name, used first.
        where: the take folder, for the messages.

    Returns:
        (folders, by_number): calibration name -> folder name for every camera whose frames are
        under another name (given or matched), and the part of it matched by number (what to
        tell the user), both in calibration order. Cameras without a folder are absent.

    Raises:
        OptionError: ``given`` names a camera the calibration lacks or a folder the take lacks,
            or one of them twice.
        CameraMatchError: two calibration cameras, or two folders, share the number a match
            needs (names them).
    """
    calibration = list(calibration)
    available = sorted(set(folders))
    pairs = list(given.items() if isinstance(given, Mapping) else given or ())
    mapped: dict[str, str] = {}
    for calib, folder in pairs:
        if calib not in calibration:
            raise OptionError("--camera-map", f"cameras of the calibration ({', '.join(calibration)})", calib)
        if folder not in available:
            listed = ", ".join(available) or "none"
            raise OptionError("--camera-map", f"frame folders of {where} ({listed})", folder)
        if calib in mapped or folder in mapped.values():
            raise OptionError("--camera-map", "each camera and each folder once", f"{calib}={folder}")
        mapped[calib] = folder
    free = [f for f in available if f not in mapped.values()]
    todo = [c for c in calibration if c not in mapped and c not in free]
    free = [f for f in free if f not in calibration]  # a folder of a camera's own name is that camera's
    by_number: dict[str, str] = {}
    numbers = {c: camera_number(c) for c in todo}
    folder_numbers = {f: camera_number(f) for f in free}
    clashes = []
    for calib in todo:
        n = numbers[calib]
        if n is None:
            continue
        twins = [c for c in todo if numbers[c] == n]
        found = [f for f in free if folder_numbers[f] == n]
        if len(twins) > 1 and found:
            clashes.append(f"calibration cameras {' and '.join(twins)} {_all(twins)} number {n}")
        elif len(found) > 1:
            clashes.append(f"folders {' and '.join(found)} {_all(found)} number {n} (for {calib})")
        elif found:
            by_number[calib] = found[0]
    if clashes:
        unique = list(dict.fromkeys(clashes))
        raise CameraMatchError(
            f"{where}: cannot match the calibration's cameras to the frame folders by number: "
            f"{'; '.join(unique)}; give --camera-map CALIB=FOLDER,... (cameras: {', '.join(calibration)}; "
            f"folders: {', '.join(available)})"
        )
    mapped.update(by_number)
    order = {c: i for i, c in enumerate(calibration)}
    mapped = dict(sorted(mapped.items(), key=lambda kv: order[kv[0]]))
    return {c: f for c, f in mapped.items() if c != f}, by_number


def _all(names: list[str]) -> str:
    return "both have" if len(names) == 2 else "all have"


def describe_matches(by_number: Mapping[str, str]) -> str:
    """One line for the user: ``cameras matched by number: int_cam01_img -> cam01, ...``."""
    return "cameras matched by number: " + ", ".join(f"{c} -> {f}" for c, f in by_number.items())
