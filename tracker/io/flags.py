"""The values of frames.csv's ``flags`` column in plain words (``describe_flag``).

A frame's flags are failures (:data:`tracker.io.results.FAILURE_FLAGS`: the frame's ``failed``
is 1, ``flagged_frames`` counts it) or notes (:data:`NOTE_FLAGS`: something happened and was
handled). docs/formats.md, "Frame flags", has one row per flag with what to do about it, and
tests/end_to_end/test_user_output.py checks that it lists every flag the code writes.
"""

from __future__ import annotations

from tracker.io.results import FAILURE_FLAGS

__all__ = ["FAILURE_FLAGS", "MEANINGS", "NOTE_FLAGS", "describe_flag", "flag_key"]

#: Notes (not failures); ``<camera>`` / ``<limb>`` stand for the camera's or the limb's name.
NOTE_FLAGS = ("recovered", "refound:<limb>", "dropped:<camera>", "empty:<camera>")

#: One short phrase per flag, for the track report; ``{name}`` is the camera or the limb.
MEANINGS = {
    "no_evidence": "no camera showed a silhouette: the pose coasted on its velocity",
    "few_points": "too few of the model's contour points fell on the images to fit",
    "jump": "the fit's chamfer distance jumped far above the recent frames'",
    "outside_volume": "keypoints left the part of space that 3 cameras see",
    "limits": "4 or more joints suddenly at their limits",
    "unexplained": "part of the silhouettes' outline lies far from the model (above the take's own floor): a limb lost",
    "mismatch": "the model's silhouettes disagree with the observed ones (above the take's own floor): a limb lost",
    "solver_error": "the fit gave no finite result: the prediction was kept",
    "lost_view": "a camera lost the person (its empty:<camera> note names it)",
    "recovered": "a doubtful fit was redone and the redo passed every check",
    "refound:<limb>": "the lost-limb search re-placed the {name}",
    "dropped:<camera>": "{name}'s frame was missing or unreadable: tracked without that view",
    "empty:<camera>": "{name} showed no silhouette where the person was predicted",
}


def flag_key(flag: str) -> str:
    """The documented form of a flag: ``empty:cam03`` -> ``empty:<camera>``,
    ``refound:left_arm`` -> ``refound:<limb>``; a failure flag as it is."""
    kind, sep, _ = flag.partition(":")
    if not sep:
        return flag
    return next((key for key in NOTE_FLAGS if key.startswith(kind + ":")), flag)


def describe_flag(flag: str) -> str:
    """A flag in plain words: ``empty:cam03`` -> "cam03 showed no silhouette where the person
    was predicted"; a flag it does not know, as it is."""
    meaning = MEANINGS.get(flag_key(flag))
    if meaning is None:
        return flag
    name = flag.partition(":")[2]
    return meaning.format(name=name.replace("_", " ") if flag.startswith("refound:") else name)
