"""Rows the red-team campaign (issue 13, run from outside the repo) found that the parser table cannot hold:
sources without a fuzz target (4Seasons, kapture folders). Each: exit 1, one line naming the file (and line),
no traceback, the source unchanged and nothing written."""

from __future__ import annotations

from pathlib import Path

import numpy as np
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


@pytest.mark.parametrize("data, text", [(b"\x82\xffgarbage", "found the byte 0x82 at offset 0"),
                                        (b"[" * 100_000 + b"]" * 100_000, "nested at most"),
                                        (b"{\"a\": ", "invalid JSON")])
def test_a_broken_report_that_evaluate_adds_to_is_refused_naming_it(tmp_path, data, text):
    """``lsi evaluate --report FILE`` goes through add_section: a non-UTF-8 report was a UnicodeDecodeError."""
    from lsi_tools.core.errors import LsiError
    from lsi_tools.validate.report import add_section

    (tmp_path / "r.json").write_bytes(data)
    with pytest.raises(LsiError, match="r.json") as e:
        add_section(tmp_path / "r.json", {"id": "x", "title": "X"})
    assert text in str(e.value) and (tmp_path / "r.json").read_bytes() == data


def test_a_damaged_feature_cache_is_computed_again_not_a_crash(tmp_path):
    torch = pytest.importorskip("torch")
    from torch_fakes import image_dataset

    from lsi_tools.torch.features import _cache_file, cached_features

    class Flat(torch.nn.Module):  # 1280 features from the mean colour: no weights to load
        def forward(self, x):
            return x.mean((2, 3)).repeat(1, 427)[:, :1280]

    root = image_dataset(tmp_path, ["train", "test"] * 3, h=16, w=16)
    cache = _cache_file(root, 16, 16, 1, 0)
    cache.parent.mkdir(parents=True)
    cache.write_bytes(b"\x93NUMPY garbage, not an npz")
    ids, feats = cached_features(root, "s", ["train"], 1, 16, 16, 0, Flat)
    assert feats.shape == (3, 1, 1280) and np.isfinite(feats).all()
    with np.load(cache) as z:  # replaced by a good cache
        assert sorted(z["ids"].tolist()) == sorted(ids.tolist())
