"""Tests of tracker.io.trc: reading real and odd TRC files, writing, streaming."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import NO_SHARED_MOTIONS
from conftest import SHARED_MOTIONS as MOTIONS

from tracker.errors import FormatError
from tracker.io.trc import TrcWriter, read_trc, write_trc

CLIPS = ["walk", "run", "kick", "punch", "dance_a"]
NAMES = (
    "Hip RHip RKnee RAnkle RBigToe LHip LKnee LAnkle LBigToe Neck Head "
    "RShoulder RElbow RWrist LShoulder LElbow LWrist"
).split()


def header_value(path: Path, key: str) -> str:
    lines = path.read_text().splitlines()
    return dict(zip(lines[1].split("\t"), lines[2].split("\t"), strict=True))[key].strip()


def random_points(rng: np.random.Generator, F: int, K: int) -> np.ndarray:
    return rng.uniform(-2.0, 2.0, (F, K, 3))


@pytest.mark.skipif(not MOTIONS.is_dir(), reason=NO_SHARED_MOTIONS)
@pytest.mark.parametrize("clip", CLIPS)
def test_read_shared_clips_gives_the_17_markers_and_header_frame_count(clip):
    path = MOTIONS / f"{clip}.trc"
    trc = read_trc(path)
    assert trc.names == tuple(NAMES)
    assert trc.points.shape == (int(header_value(path, "NumFrames")), 17, 3)
    assert trc.rate == float(header_value(path, "DataRate"))
    assert trc.units == "m"
    assert np.isfinite(trc.points).all()
    np.testing.assert_array_equal(trc.frame_numbers, np.arange(1, trc.n_frames + 1))
    # Z-up metres: the head is above the ankles, at a human height.
    head, ankle = trc.marker("Head")[:, 2], trc.marker("LAnkle")[:, 2]
    assert (head > ankle).all() and 1.0 < np.median(head - ankle) < 2.0
    np.testing.assert_allclose(np.diff(trc.times), 1 / trc.rate, atol=2e-6)  # 6-decimal times


def test_write_then_read_round_trips_to_1e_9_m(tmp_path):
    rng = np.random.default_rng(0)
    P = random_points(rng, 20, 5)
    times = np.sort(rng.uniform(0, 2, 20))
    names = ["a", "b", "c", "d", "e"]
    write_trc(tmp_path / "x.trc", names, P, rate=60.0, times=times)
    trc = read_trc(tmp_path / "x.trc")
    assert trc.names == tuple(names) and trc.rate == 60.0 and trc.units == "m"
    # 10 decimals written: rounding error <= 5e-11 m.
    np.testing.assert_allclose(trc.points, P, rtol=0, atol=1e-9)
    np.testing.assert_allclose(trc.times, times, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(trc.frame_numbers, np.arange(1, 21))


def test_shared_clip_rewritten_reads_back_equal(tmp_path):
    src = MOTIONS / "kick.trc"
    if not src.exists():
        pytest.skip(NO_SHARED_MOTIONS)
    trc = read_trc(src)
    write_trc(tmp_path / "k.trc", trc.names, trc.points, trc.rate, trc.times)
    again = read_trc(tmp_path / "k.trc")
    np.testing.assert_array_equal(again.points, trc.points)  # 6-decimal inputs: exact
    np.testing.assert_array_equal(again.times, trc.times)


def test_write_in_mm_and_y_up_reads_back_in_metres_z_up(tmp_path):
    rng = np.random.default_rng(1)
    P = random_points(rng, 4, 3)
    write_trc(tmp_path / "mm.trc", "abc", P, rate=100, units="mm", up="y")
    raw = read_trc(tmp_path / "mm.trc")  # as if Z-up: axes not converted
    # Pose2Sim's Y-up axes: file (X, Y, Z) = our (y, z, x)
    np.testing.assert_allclose(raw.points[..., 0], P[..., 1], atol=1e-12)
    np.testing.assert_allclose(raw.points[..., 1], P[..., 2], atol=1e-12)
    np.testing.assert_allclose(raw.points[..., 2], P[..., 0], atol=1e-12)
    trc = read_trc(tmp_path / "mm.trc", up="y")
    assert trc.units == "mm"
    np.testing.assert_allclose(trc.points, P, rtol=0, atol=1e-12)
    first = (tmp_path / "mm.trc").read_text().splitlines()[6].split("\t")
    assert float(first[2]) == pytest.approx(1000 * P[0, 0, 1])  # the file holds millimetres


TEMPLATE = (
    "PathFileType\t4\t(X/Y/Z)\tt.trc\n"
    "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame"
    "\tOrigNumFrames\n"
    "30.0\t30.0\t{n}\t{k}\t{units}\t30.0\t1\t{n}\n"
    "Frame#\tTime\t{names}\n"
    "\t\t{axes}\n"
    "\n"
)
HEAD3 = {"k": 3, "names": "A\t\t\tB\t\t\tC\t\t", "axes": "X1\tY1\tZ1\tX2\tY2\tZ2\tX3\tY3\tZ3"}


@pytest.fixture
def trc_file(tmp_path):
    """Write text to a file in tmp_path and return its path."""

    def write(text: str, name: str = "t.trc") -> Path:
        path = tmp_path / name
        path.write_text(text)
        return path

    return write


def test_y_up_file_converts_to_z_up(trc_file):
    # One marker at X=1, Y=2 (up), Z=3 in Pose2Sim's Y-up axes, (X, Y, Z) = (y, z, x) of ours:
    # in our Z-up frame it is 3 forward, 1 to the left, 2 up.
    text = TEMPLATE.format(n=1, k=1, units="m", names="M\t\t", axes="X1\tY1\tZ1")
    text += "1\t0.0\t1.0\t2.0\t3.0\n"
    path = trc_file(text)
    np.testing.assert_array_equal(read_trc(path, up="y").points[0, 0], [3.0, 1.0, 2.0])
    np.testing.assert_array_equal(read_trc(path).points[0, 0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="up"):
        read_trc(path, up="x")


def test_blank_cells_and_short_rows_read_as_nan_exactly_there(trc_file):
    rows = [
        "1\t0.0\t1\t2\t3\t\t\t\t7\t8\t9",  # B missing (blank cells)
        "2\t0.033\t1\t2\t3\t4\t5\t6",  # C missing (short row)
        "3\t0.066\t1\t\t3\t4\t5\t6\t7\t8\t9\t\t",  # A.y missing, trailing empty cells
        "",
        "4\t0.1\t1\t2\t3\t4\t5\t6\t7\t8\t9\r",  # CRLF
    ]
    trc = read_trc(trc_file(TEMPLATE.format(n=4, units="m", **HEAD3) + "\n".join(rows) + "\n"))
    nan = np.isnan(trc.points)
    expected = np.zeros((4, 3, 3), bool)
    expected[0, 1] = expected[1, 2] = True
    expected[2, 0, 1] = True
    np.testing.assert_array_equal(nan, expected)
    np.testing.assert_array_equal(trc.points[3].ravel(), np.arange(1, 10))
    np.testing.assert_array_equal(trc.frame(0)["C"], [7, 8, 9])
    np.testing.assert_array_equal(trc.frame_numbers, [1, 2, 3, 4])


def test_nan_markers_are_written_as_blank_cells(tmp_path):
    P = np.arange(2 * 3 * 3, dtype=float).reshape(2, 3, 3)
    P[0, 1] = np.nan
    P[1, 2, 0] = np.nan
    write_trc(tmp_path / "n.trc", "ABC", P, 30)
    row = (tmp_path / "n.trc").read_text().splitlines()[6].split("\t")
    assert row[5:8] == ["", "", ""]
    np.testing.assert_array_equal(np.isnan(read_trc(tmp_path / "n.trc").points), np.isnan(P))


def test_marker_lookup_lists_names_when_missing(trc_file):
    trc = read_trc(trc_file(TEMPLATE.format(n=1, units="m", **HEAD3) + "1\t0\t1\t2\t3\n"))
    np.testing.assert_array_equal(trc.marker("A"), [[1, 2, 3]])
    with pytest.raises(FormatError, match="A, B, C"):
        trc.marker("Z")


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ("hello\n", "line 1"),
        (TEMPLATE.replace("\tUnits", "\tUnitz").format(n=1, units="m", **HEAD3), "'Units'"),
        (TEMPLATE.format(n="x", units="m", **HEAD3), "'NumFrames'"),
        (TEMPLATE.format(n=1, units="furlong", **HEAD3), "Units"),
        (TEMPLATE.format(n=1, units="m", k=2, names="A\t\t\tB\t\t\tC", axes=""), "NumMarkers"),
        (TEMPLATE.format(n=1, units="m", **HEAD3) + "1\t0.0\t1\t2\t3\t4\tfive\t6\n", "line 7"),
        (TEMPLATE.format(n=1, units="m", **HEAD3) + "1\t0.0\t1\t2\t3\t4\tfive\t6\n", "'B' Y2"),
        (TEMPLATE.format(n=1, units="m", **HEAD3) + "one\t0.0\t1\t2\t3\n", "Frame#"),
        (TEMPLATE.format(n=1, units="m", **HEAD3) + "1\tnow\t1\t2\t3\n", "Time"),
        (TEMPLATE.format(n=1, units="m", **HEAD3) + "1\t0\t" + "1\t" * 10 + "\n", "more"),
        (TEMPLATE.format(n=1, units="m", k=2, names="A\t\t\tA", axes=""), "duplicate"),
    ],
)
def test_malformed_trc_raises_format_error_naming_file_and_place(trc_file, text, where):
    path = trc_file(text, "bad.trc")
    with pytest.raises(FormatError) as info:
        read_trc(path)
    assert str(path) in str(info.value) and where in str(info.value)


def test_missing_file_raises_format_error(tmp_path):
    with pytest.raises(FormatError, match="nope.trc"):
        read_trc(tmp_path / "nope.trc")


def test_frame_count_disagreeing_with_header_warns_and_keeps_rows(trc_file):
    text = TEMPLATE.format(n=5, units="m", **HEAD3) + "1\t0\t1\t2\t3\n2\t0.1\t1\t2\t3\n"
    with pytest.warns(UserWarning, match="NumFrames = 5"):
        trc = read_trc(trc_file(text))
    assert trc.n_frames == 2


def test_streaming_writer_leaves_readable_file_after_every_row(tmp_path):
    rng = np.random.default_rng(2)
    P = random_points(rng, 6, len(NAMES))
    P[3, 4] = np.nan
    path = tmp_path / "live.trc"
    with TrcWriter(path, NAMES, rate=30.0) as w:
        assert read_trc(path).n_frames == 0
        for i, frame in enumerate(P):
            w.append(frame)
            partial = read_trc(path)  # no warning: NumFrames is patched after each row
            assert partial.n_frames == i + 1
            assert header_value(path, "NumFrames") == str(i + 1)
            np.testing.assert_allclose(partial.points, P[: i + 1], atol=1e-9, equal_nan=True)
    assert header_value(path, "NumFrames") == "6" and header_value(path, "OrigNumFrames") == "6"
    trc = read_trc(path)
    np.testing.assert_allclose(trc.times, np.arange(6) / 30.0, atol=1e-9)
    np.testing.assert_array_equal(trc.frame_numbers, np.arange(1, 7))
    with pytest.raises(FormatError, match="closed"):
        w.append(P[0])


def test_streaming_writer_keeps_rows_written_before_an_exception(tmp_path):
    path = tmp_path / "crash.trc"
    with pytest.raises(RuntimeError), TrcWriter(path, ["a"], rate=10, units="mm") as w:
        w.append(np.ones((1, 3)), time=0.5, frame_number=7)
        raise RuntimeError("tracker crashed")
    trc = read_trc(path)
    assert trc.n_frames == 1 and trc.frame_numbers[0] == 7 and trc.times[0] == 0.5
    np.testing.assert_allclose(trc.points, np.ones((1, 1, 3)), atol=1e-12)


def test_writer_rejects_bad_input(tmp_path):
    with pytest.raises(FormatError, match=r"\(\.\.\., 2, 3\)"):
        write_trc(tmp_path / "a.trc", ["a", "b"], np.zeros((3, 4, 3)), 30)
    with pytest.raises(FormatError, match="duplicate"):
        write_trc(tmp_path / "a.trc", ["a", "a"], np.zeros((3, 2, 3)), 30)
    with pytest.raises(FormatError, match="marker name"):
        write_trc(tmp_path / "a.trc", ["a\tb"], np.zeros((3, 1, 3)), 30)
    with pytest.raises(FormatError, match="infinite"):
        write_trc(tmp_path / "a.trc", ["a"], np.full((3, 1, 3), np.inf), 30)
    with pytest.raises(FormatError, match="rate"):
        write_trc(tmp_path / "a.trc", ["a"], np.zeros((3, 1, 3)), 0)
    with pytest.raises(ValueError, match="units"):
        write_trc(tmp_path / "a.trc", ["a"], np.zeros((3, 1, 3)), 30, units="in")
    assert not list(tmp_path.iterdir())  # nothing half-written


def test_first_keeps_the_first_frames_and_all_when_asked_for_more(tmp_path):
    points = np.arange(4 * 2 * 3, dtype=float).reshape(4, 2, 3)
    write_trc(tmp_path / "m.trc", ("A", "B"), points, rate=50.0)
    trc = read_trc(tmp_path / "m.trc")
    two = trc.first(2)
    assert two.points.shape == (2, 2, 3) and np.allclose(two.points, points[:2])
    assert (
        list(two.frame_numbers) == list(trc.frame_numbers[:2]) and two.rate == 50.0 and two.names == trc.names
    )
    assert trc.first(10).n_frames == 4
