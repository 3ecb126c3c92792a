"""kapture's sensors.txt reads numbers by the one grammar (core.numbers), like every other text reader: Python's
float() would take '6_40', full-width digits or padded blanks as numbers (issue 21, class 7)."""

from __future__ import annotations

import pytest
from kit import assert_refused, convert, snapshot
from test_kapture import SENSORS, hand_kapture


@pytest.mark.parametrize("width, height, focal", [
    ("6_40", "480", "500"),          # Python: 640
    ("\uff16\uff14\uff10", "480", "500"),  # full-width 640
    ("640", "480", "5_00"),          # a focal length with an underscore
    ("640", "480", "\u0665\u0660\u0660"),  # Arabic-Indic 500
])
def test_sensor_numbers_outside_the_grammar_are_refused_at_their_line(tmp_path, width, height, focal):
    src = hand_kapture(tmp_path / "src")
    path = src / "sensors" / "sensors.txt"
    lines = path.read_text(encoding="utf-8").splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith("cam0,"))
    assert lines[k] == SENSORS[0]
    lines[k] = f"cam0, l, camera, PINHOLE, {width}, {height}, {focal}, 500, 320, 240"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    before = snapshot(src)
    assert_refused(convert("kapture", src, tmp_path / "out"), f"sensors.txt:{k + 1}")
    assert snapshot(src) == before and not (tmp_path / "out").exists()
