"""Hostile rigs and careless rig / kapture inputs: a rig of too many cameras is refused before any per-camera
work in every rig format, a legal 1000-camera rig reads quickly, a wrong time unit never wraps int64, and a
list whose images are missing says so."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import yaml
from hostile_kit import assert_one_line, run_cli
from kit import convert, write_png
from rig_fakes import camera, two_sample_capture

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.limits import DEFAULTS
from lsi_tools.ingest.readers.rigs import read_rig

T = [[1.0, 0.0, 0.0, 0.1], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
KAPTURE_HEAD = "# kapture format: 1.1\n"


def lsi_rig(path: Path, n: int) -> Path:
    cams = [f"  - {{id: c{i}, rig_from_cam: {{q_wxyz: [1, 0, 0, 0], t: [{i}, 0, 0]}}}}\n" for i in range(n)]
    path.write_text("lsi_rig: 1\nrig_id: r\ncameras:\n" + "".join(cams))
    return path


def lsi_json(path: Path, n: int) -> Path:
    path.write_text(json.dumps({"lsi_rig": 1, "rig_id": "r", "cameras": [
        {"id": f"c{i}", "rig_from_cam": {"q_wxyz": [1, 0, 0, 0], "t": [i, 0, 0]}} for i in range(n)]}))
    return path


def kalibr(path: Path, n: int) -> Path:
    cam = ("  camera_model: pinhole\n  intrinsics: [460.0, 458.0, 367.0, 248.0]\n  distortion_model: radtan\n"
           "  distortion_coeffs: [-0.28, 0.07, 0.0002, 0.00002]\n  resolution: [752, 480]\n")
    chain = "  T_cn_cnm1:\n" + "".join(f"  - {r}\n" for r in T)
    path.write_text("".join(f"cam{i}:\n{cam}{chain if i else ''}" for i in range(n)))
    return path


def colmap(path: Path, n: int) -> Path:
    cams = [{"image_prefix": "c0/", "ref_sensor": True}] + [
        {"image_prefix": f"c{i}/", "cam_from_rig_rotation": [1, 0, 0, 0], "cam_from_rig_translation": [i, 0, 0]}
        for i in range(1, n)]
    path.write_text(json.dumps([{"cameras": cams}]))
    return path


def kapture_rig(path: Path, n: int) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(KAPTURE_HEAD + "".join(f"rig, c{i}, 1, 0, 0, 0, {i}, 0, 0\n" for i in range(n)))
    return path


WRITERS = {"rig.yaml": lsi_rig, "rig.json": lsi_json, "camchain.yaml": kalibr, "rig_config.json": colmap,
           "sensors/rigs.txt": kapture_rig}


@pytest.mark.parametrize("name", WRITERS)
def test_a_rig_over_the_camera_limit_is_refused_before_per_camera_work(tmp_path, name):
    n = DEFAULTS["cameras"] + 1
    path = WRITERS[name](tmp_path / name, n)
    t0 = time.perf_counter()
    with pytest.raises(SourceLayoutError) as e:
        read_rig(path)
    assert "at most 1,000 cameras" in str(e.value) and f"{n:,} cameras" in str(e.value), str(e.value)
    assert "LSI_LIMIT_CAMERAS" in str(e.value)
    assert time.perf_counter() - t0 < 5.0


@pytest.mark.parametrize("name", WRITERS)
def test_a_rig_at_the_camera_limit_reads_in_a_few_seconds(tmp_path, name):
    path = WRITERS[name](tmp_path / name, DEFAULTS["cameras"])
    t0 = time.perf_counter()
    rig = read_rig(path)
    took = time.perf_counter() - t0
    assert len(rig.cameras) == DEFAULTS["cameras"]
    assert took < 8.0, f"{took:.2f} s for a 1000-camera rig"


def test_the_camera_limit_is_an_option(tmp_path, monkeypatch):
    path = lsi_rig(tmp_path / "rig.yaml", 3)
    monkeypatch.setenv("LSI_LIMIT_CAMERAS", "2")
    with pytest.raises(SourceLayoutError, match="3 cameras"):
        read_rig(path)
    monkeypatch.setenv("LSI_LIMIT_CAMERAS", "3")
    assert len(read_rig(path).cameras) == 3


def test_a_kalibr_camera_key_of_thousands_of_digits_is_no_traceback(tmp_path):
    path = kalibr(tmp_path / "camchain.yaml", 2)
    # an explicit key ('? ') may be longer than the 1024 characters of a plain one
    path.write_text(path.read_text() + "? cam" + "1" * 5000 + "\n: {camera_model: pinhole}\n"
                    + "? T_cam" + "1" * 5000 + "_cam0\n: " + json.dumps(T) + "\n")
    assert read_rig(path).camera_ids() == ["cam0", "cam1"]


def test_more_kalibr_pair_transforms_than_cameras_are_refused(tmp_path):
    path = kalibr(tmp_path / "camchain.yaml", 2)
    pairs = "".join(f"T_cam1_cam{'0' * k}0:\n" + "".join(f"- {r}\n" for r in T) for k in range(1, 5))
    path.write_text(path.read_text() + pairs)
    with pytest.raises(SourceLayoutError, match="at most 2 top-level T_camN_camM"):
        read_rig(path)


@pytest.mark.parametrize("fmt, doc", [("kalibr", ["cam0", "cam1"]), ("colmap", {"cameras": []}),
                                      ("colmap", 5), ("kalibr", 5), ("lsi", ["lsi_rig"])])
def test_a_forced_format_on_the_wrong_shape_is_one_line(tmp_path, fmt, doc):
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(SourceLayoutError):
        read_rig(path, fmt)


def test_the_kalibr_chain_is_walked_in_file_order_when_it_has_loops(tmp_path):
    """Edges (1,0), (2,1) and a loop-closing T_cam2_cam0 that disagrees: the chain reaches cam2 through cam1
    (the first edge that reaches it in file order), and the loop edge is a warning."""
    path = kalibr(tmp_path / "camchain.yaml", 3)
    far = [[1.0, 0.0, 0.0, 5.0], *T[1:]]
    path.write_text(path.read_text() + "T_cam2_cam0:\n" + "".join(f"- {r}\n" for r in far))
    rig = read_rig(path)
    assert [round(float(c.t_rig_from_cam[0]), 9) for c in rig.cameras] == [0.0, -0.1, -0.2]
    assert any("T_cam2_cam0 disagrees" in n for n in rig.notes)


# --- kapture time units -------------------------------------------------------------------------------------

def kapture_folder(root: Path, ts: list[int], images: bool = False) -> Path:
    s = root / "sensors"
    s.mkdir(parents=True)
    (s / "sensors.txt").write_text(KAPTURE_HEAD + "cam0, , camera, PINHOLE, 640, 480, 500, 500, 320, 240\n")
    (s / "trajectories.txt").write_text(KAPTURE_HEAD + "".join(f"{t}, cam0, 1, 0, 0, 0, {k}, 0, 0\n"
                                                               for k, t in enumerate(ts)))
    (s / "records_camera.txt").write_text(KAPTURE_HEAD + "".join(f"{t}, cam0, cam0/{k}.png\n"
                                                                 for k, t in enumerate(ts)))
    if images:
        write_png(s / "records_data" / "cam0" / "0.png", 640, 480)
    return root


US = [1_600_000_000_000_000, 1_600_000_000_100_000]  # microseconds since 1970, as kapture usually has


def test_seconds_asked_of_microsecond_kapture_data_is_refused_naming_the_option(tmp_path):
    src = kapture_folder(tmp_path / "k", US)
    res = run_cli("convert", "kapture", src, tmp_path / "out", "--time-unit", "s", "-q")
    assert_one_line(res, "records_camera.txt:2", "--time-unit s", str(US[0]), code=1)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("unit, ts, ok", [
    ("us", US, True), ("ms", [1_600_000_000_000, 1_600_000_000_100], True), ("ns", [t * 1000 for t in US], True),
    ("s", [-5, 7], True), ("ms", US, False), ("ns", [-(1 << 63), 0], False), ("us", [(1 << 63) - 1, 0], False),
])
def test_every_time_unit_is_checked_for_int64_and_negative_times_are_kept(tmp_path, unit, ts, ok):
    src = kapture_folder(tmp_path / "k", ts)
    res = convert("kapture", src, tmp_path / "out", "--time-unit", unit)
    if ok:
        assert res.code == 0, res.err
        import pyarrow.parquet as pq

        got = sorted(pq.read_table(tmp_path / "out" / "frames.parquet").column("timestamp_us").to_pylist())
        per_us = {"s": 1_000_000, "ms": 1_000, "us": 1, "ns": 1e-3}[unit]
        assert got == sorted(round(t * per_us) for t in ts)
    else:
        assert res.code == 1 and "--time-unit" in res.err and "Traceback" not in res.err, res.err


# --- missing images ---------------------------------------------------------------------------------------

def rig_capture(root: Path, make: int) -> list[object]:
    paths = two_sample_capture(root, [camera("cam0")], [(0.25, "cam0", "a.jpg"), (0.5, "cam0", "b.jpg"),
                                                        (0.75, "cam0", "c.jpg")])
    for name in ["a.jpg", "b.jpg", "c.jpg"][:make]:
        write_png(root / name, 640, 480)
    return ["--rig", paths["rig"], "--trajectory", paths["trajectory"], "--images", paths["images"],
            "--max-gap-ms", "2000"]


def test_a_rig_list_whose_every_image_is_missing_converts_with_a_warning(tmp_path):
    res = run_cli("convert", "rig", *rig_capture(tmp_path / "src", 0), tmp_path / "out")
    assert res.code == 0, res.err
    assert "warning: all 3 of 3 images missing" in " ".join(res.err.split()) and "a.jpg" in res.err, res.err
    notes = json.loads((tmp_path / "out" / "dataset.json").read_text())["notes"]
    assert any(n.startswith("warning: all 3 of 3 images missing") for n in notes)


def test_a_rig_list_with_some_images_missing_says_how_many(tmp_path):
    res = run_cli("convert", "rig", *rig_capture(tmp_path / "src", 1), tmp_path / "out")
    assert res.code == 0, res.err
    assert "2 of 3 images missing" in " ".join(res.err.split()), res.err


def test_a_kapture_whose_every_image_is_missing_warns(tmp_path):
    res = run_cli("convert", "kapture", kapture_folder(tmp_path / "k", US), tmp_path / "out")
    assert res.code == 0 and "warning: all 2 of 2 images missing" in " ".join(res.err.split()), res.err
    res = run_cli("convert", "kapture", kapture_folder(tmp_path / "k2", US, images=True), tmp_path / "out2")
    assert res.code == 0 and "1 of 2 images missing" in " ".join(res.err.split()), res.err
