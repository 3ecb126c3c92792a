"""Rows the red-team campaign (issue 13, run from outside the repo) found that the parser table cannot hold:
sources without a fuzz target (4Seasons, kapture folders). Each: exit 1, one line naming the file (and line),
no traceback, the source unchanged and nothing written."""

from __future__ import annotations

from pathlib import Path

import pytest
from kit import assert_refused, lsi, snapshot
from test_fourseasons import HAND, write_recording
from test_kapture import hand_kapture

REC = "recording_2020-10-07_14-47-51"


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, (old, text[:300])
    path.write_text(text.replace(old, new, 1))


@pytest.mark.parametrize("file, old, new, needles", [
    # a huge but finite centre overflows on the way to ECEF/ENU: refused at its line, not as NaN "converted frames"
    (f"{REC}/GNSSPoses.txt", ",10.0,0.0,0.0,", ",1e308,0.0,0.0,", ["GNSSPoses.txt:3", "a pose that stays finite"]),
    ("calibration/undistorted_calib_stereo.txt", "-0.3005", "1e308",
     ["undistorted_calib_stereo.txt", "keep every camera on the globe", "cam1"]),
    (f"{REC}/Transformations.txt", "4180286.627498843", "1e308",
     ["Transformations.txt", "place the first posed frame on the globe"]),
])
def test_4seasons_coordinates_off_the_globe_are_refused_at_their_file(tmp_path, file, old, new, needles):
    rec = write_recording(tmp_path / "src", HAND)
    _edit(tmp_path / "src" / file, old, new)
    before = snapshot(tmp_path / "src")
    assert_refused(lsi("convert", "4seasons", rec, tmp_path / "out", "--images", "none"), *needles)
    assert snapshot(tmp_path / "src") == before and not (tmp_path / "out").exists()


def test_4seasons_times_txt_that_is_a_folder_is_not_taken_as_absent(tmp_path):
    rec = write_recording(tmp_path / "src", HAND)
    (rec / "times.txt").unlink()
    (rec / "times.txt").mkdir()
    assert_refused(lsi("convert", "4seasons", rec, tmp_path / "out"), "times.txt", "found a folder")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("file, old, new, needles", [
    ("sensors.txt", "\n# sensor_id", "\n\x00# sensor_id", ["sensors.txt:2", "without control characters"]),
    ("sensors.txt", "cam0, left", "ca\x07m0, left", ["sensors.txt:3", "without control characters"]),
    ("records_camera.txt", "1000, cam0", "1000, ca\x00m0", ["records_camera.txt:3", "without NUL bytes"]),
])
def test_kapture_control_characters_are_refused_at_their_line(tmp_path, file, old, new, needles):
    src = hand_kapture(tmp_path / "src")
    _edit(src / "sensors" / file, old, new)
    before = snapshot(src)
    assert_refused(lsi("convert", "kapture", src, tmp_path / "out", "--images", "none"), *needles)
    assert snapshot(src) == before and not (tmp_path / "out").exists()


def test_kapture_rigs_txt_that_is_a_link_loop_is_not_taken_as_absent(tmp_path):
    src = hand_kapture(tmp_path / "src")
    (src / "sensors" / "rigs.txt").unlink()
    (src / "sensors" / "rigs.txt").symlink_to(src / "sensors" / "rigs.txt")
    assert_refused(lsi("convert", "kapture", src, tmp_path / "out"), "rigs.txt", "found a link loop")
