"""The next frame's evidence built beside the current fit (``tracker.evidence.lookahead``): the same
computation serial, threaded and across --resume, and the look-ahead used only where it holds
the loop's box."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from tracker.body import Body
from tracker.evidence.builder import EvidenceBuilder
from tracker.evidence.evidence import EvidenceOptions
from tracker.evidence.lookahead import EvidenceAhead, grow_box, holds
from tracker.io.take import open_take
from tracker.pipeline.options import RunOptions
from tracker.pipeline.track_take import track_take
from tracker.synth.clip import synthesise_take
from tracker.track.tracker import Tracker

FRAMES = 8


@pytest.fixture(scope="module")
def walk_take(tmp_path_factory) -> Path:
    """An 8-frame walk, 3 cameras 160x120, with background frames and its truth as init.trc."""
    take = tmp_path_factory.mktemp("ahead") / "walk"
    synthesise_take("walk", take, cameras=3, size=(160, 120), frames=FRAMES, seed=4)
    shutil.copy(take / "truth.trc", take / "init.trc")
    return take


#: A narrow margin and no growth: the regions' borders then show in the fit, so a look-ahead
#: region that depended on the thread timing (or a resume that lost it) would change q.csv.
NARROW = EvidenceOptions(margin=4.0, grow_steps=0)


def _run(
    take, out, workers, look_ahead=True, frames=None, resume=False, evidence=NARROW, process=False
) -> bytes:
    options = RunOptions(
        workers=workers,
        silhouettes="background",
        look_ahead=look_ahead,
        evidence=evidence,
        evidence_process=process,
        calibrate="off",  # the frame loop's evidence is compared here, not the shape calibration
    )
    init = None if resume else take / "init.trc"
    track_take(take, out, init_trc=init, options=options, frames=frames, resume=resume)
    return (out / "q.csv").read_bytes()


def test_look_ahead_evidence_gives_the_same_q_csv_serial_threaded_off_and_resumed(walk_take, tmp_path):
    """With background subtraction the regions always follow the look-ahead's rule: built in a
    thread beside the fit (2 workers), by the frame loop when the frame asks (1 worker, or the
    look-ahead off), or resumed halfway, q.csv is the same to the byte."""
    serial = _run(walk_take, tmp_path / "serial", workers=1)
    threaded = _run(walk_take, tmp_path / "threaded", workers=2)
    assert serial == threaded
    assert serial.count(b"\n") == FRAMES + 1  # header and every frame
    assert _run(walk_take, tmp_path / "off", workers=2, look_ahead=False) == threaded
    assert _run(walk_take, tmp_path / "default", workers=2, look_ahead=None) == threaded
    _run(walk_take, tmp_path / "resumed", workers=2, frames=4)
    assert _run(walk_take, tmp_path / "resumed", workers=2, resume=True) == threaded
    _run(walk_take, tmp_path / "resumed_off", workers=1, frames=3, look_ahead=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # who builds the evidence is no change of options
        assert _run(walk_take, tmp_path / "resumed_off", workers=2, resume=True) == threaded


def test_look_ahead_in_a_process_gives_the_same_q_csv_as_in_a_thread_and_resumed(walk_take, tmp_path):
    """tracker.evidence.server: the same evidence built in another interpreter (its arrays
    through shared memory), so the same q.csv, also across --resume and with the 5x5 mask."""
    threaded = _run(walk_take, tmp_path / "threaded", workers=2)
    assert _run(walk_take, tmp_path / "process", workers=2, look_ahead=False, process=True) == threaded
    _run(walk_take, tmp_path / "resumed", workers=1, look_ahead=False, process=True, frames=5)
    resumed = _run(walk_take, tmp_path / "resumed", workers=1, look_ahead=False, process=True, resume=True)
    assert resumed == threaded
    fast = EvidenceOptions(margin=4.0, grow_steps=0, exact_distances=False)
    serial_fast = _run(walk_take, tmp_path / "serial_fast", workers=1, evidence=fast)
    assert _run(walk_take, tmp_path / "process_fast", workers=2, process=True, evidence=fast) == serial_fast
    assert serial_fast != threaded  # the mask's distances do show


def test_a_dead_evidence_process_costs_a_warning_and_no_evidence(walk_take):
    """The server killed with a frame pending: that frame and the later ones are built in this
    process, the same evidence as the builder's own."""
    with open_take(walk_take) as opened:
        frames = opened.frames
        images = [frames.read(i) for i in (1, 2)]
        builder = EvidenceBuilder.from_take(frames, use_masks=False)
    boxes = {n: (40.0, 10.0, 120.0, 110.0) for n in images[0]}
    ahead = EvidenceAhead(builder, process=True)
    try:
        ahead.start(1, lambda: (images[0], None), boxes)
        ahead.frame(1, images[0], boxes)  # served
        assert ahead.rebuilt == 0
        ahead._server._process.kill()
        ahead._server._process.wait()
        ahead.start(2, lambda: (images[1], None), boxes)
        with pytest.warns(UserWarning, match="evidence process failed"):
            out = ahead.frame(2, images[1], boxes)
        plain = builder.frame(images[1], {n: grow_box(b, ahead.pad) for n, b in boxes.items()})
        for name in images[1]:
            assert out[name].roi == plain[name].roi
            np.testing.assert_array_equal(out[name].distance, plain[name].distance)
        assert ahead._server.failed
    finally:
        ahead.close()


def test_look_ahead_regions_track_like_one_frame_regions(walk_take, tmp_path):
    """The look-ahead's regions are larger (the two-frame prediction, grown by ``pad``) than
    regions around the one-frame prediction alone (the frame loop with ``EvidenceBuilder.frame``
    as its callback) and hold them: the fitted poses agree to well under a millimetre-sized
    change of q, and the regions do show (q differs)."""
    from tracker.ik import initial_pose_from_trc
    from tracker.io.qcsv import read_q_csv

    _run(walk_take, tmp_path / "ahead", workers=2, evidence=EvidenceOptions())
    _, q_ahead, _ = read_q_csv(tmp_path / "ahead" / "q.csv")
    options = RunOptions().tracker
    with open_take(walk_take) as opened:
        builder = EvidenceBuilder.from_take(opened.frames, use_masks=False)
        images = [opened.frames.read(i) for i in range(FRAMES)]
        body, q0 = initial_pose_from_trc(Body.from_urdf(), walk_take / "init.trc")
        tracker = Tracker(body, opened.rig, q0, options)
        outcomes = tracker.run(
            range(FRAMES), lambda i, boxes: builder.frame(images[i], boxes, skip_unboxed=True)
        )
        builder.close()
    q_one = np.array([o.q for o in outcomes])
    assert q_ahead.shape == q_one.shape == (FRAMES, Body.from_urdf().nq)
    assert np.abs(q_ahead - q_one).max() < 1e-3  # rad or m
    # with a narrow margin (NARROW) the regions' borders show in the fit: the rule is in use
    _run(walk_take, tmp_path / "narrow", workers=2)
    with open_take(walk_take) as opened:
        builder = EvidenceBuilder.from_take(opened.frames, NARROW, use_masks=False)
        tracker = Tracker(body, opened.rig, q0, options)
        outcomes = tracker.run(
            range(FRAMES), lambda i, boxes: builder.frame(images[i], boxes, skip_unboxed=True)
        )
        builder.close()
    _, q_narrow, _ = read_q_csv(tmp_path / "narrow" / "q.csv")
    assert np.abs(q_narrow - np.array([o.q for o in outcomes])).max() > 0


def test_look_ahead_is_used_where_it_holds_the_box_and_rebuilt_where_not(walk_take):
    with open_take(walk_take) as opened:
        frames, rig = opened.frames, opened.rig
        images = frames.read(1)
        builder = EvidenceBuilder.from_take(frames, use_masks=False)
    from tracker.ik import initial_pose_from_trc

    body, q0 = initial_pose_from_trc(Body.from_urdf(), walk_take / "init.trc")
    boxes = Tracker(body, rig, q0).predicted_boxes(q0)
    first, second, *rest = rig.names
    moved = dict(boxes)
    x0, y0, x1, y1 = boxes[second]
    moved[second] = (x0 + 30, y0, x1 + 30, y1)  # outside its look-ahead box grown by pad
    for threaded in (False, True):
        ahead = EvidenceAhead(builder, pad=5.0, threaded=threaded)
        ahead.start(1, lambda: (images, None), boxes)
        out = ahead.frame(1, images, moved)
        assert list(out) == list(images)
        assert ahead.views == len(rig) and ahead.rebuilt == 1
        plain = builder.frame(images, moved, skip_unboxed=True)
        assert out[second].roi == plain[second].roi  # rebuilt around the loop's box
        a, b = out[first].roi, plain[first].roi  # the look-ahead's region holds the plain one
        assert holds((a.x0, a.y0, a.x1, a.y1), (b.x0, b.y0, b.x1, b.y1))
        assert (a.x1 - a.x0) * (a.y1 - a.y0) > (b.x1 - b.x0) * (b.y1 - b.y0)
        ahead.close()


def test_a_look_ahead_for_another_frame_is_not_used(walk_take):
    with open_take(walk_take) as opened:
        frames = opened.frames
        images = frames.read(2)
        builder = EvidenceBuilder.from_take(frames, use_masks=False)
    boxes = {n: (40.0, 10.0, 120.0, 110.0) for n in images}
    ahead = EvidenceAhead(builder, threaded=True)
    ahead.start(1, lambda: (images, None), boxes)
    ahead.frame(2, images, boxes)
    assert ahead.views == 0  # built afresh
    ahead.close()


def test_box_helpers():
    assert grow_box((1.0, 2.0, 3.0, 4.0), 2.0) == (-1.0, 0.0, 5.0, 6.0)
    assert grow_box(None, 2.0) is None
    assert holds((0, 0, 10, 10), (1, 1, 9, 10))
    assert not holds((0, 0, 10, 10), (1, 1, 11, 9))
    assert not holds(None, (1, 1, 2, 2))


def test_an_evidence_process_that_cannot_start_is_a_clear_error_at_once(walk_take, monkeypatch):
    """A child that exits at start-up (here: the interpreter replaced by ``false``) is reported
    within the listener's one-second poll, with its exit code, not after the 60 s timeout."""
    import sys
    import time

    from tracker.errors import EvidenceError

    with open_take(walk_take) as opened:
        builder = EvidenceBuilder.from_take(opened.frames, use_masks=False)
    monkeypatch.setattr(sys, "executable", shutil.which("false") or "/bin/false")
    t0 = time.perf_counter()
    with pytest.raises(EvidenceError, match="did not start .exit code 1"):
        EvidenceAhead(builder, process=True)
    assert time.perf_counter() - t0 < 10.0
