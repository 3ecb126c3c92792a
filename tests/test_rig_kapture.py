"""kapture files in ``lsi convert rig``: rigs.txt as --rig, records_camera.txt as --images."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from kit import assert_refused, convert, lsi, snapshot

from lsi_tools.core.io import read_dataset
from lsi_tools.core.schema import column_array, pose_arrays
from lsi_tools.ingest.readers.rigs import read_rig

C, S = float(np.cos(np.pi / 4)), float(np.sin(np.pi / 4))
HEAD = "# kapture format: 1.1\n"


def write(root: Path, rigs: list[str] | None = None) -> Path:
    sdir = root / "sensors"
    sdir.mkdir(parents=True, exist_ok=True)
    (sdir / "sensors.txt").write_text(HEAD + "# sensor_id, name, sensor_type, [sensor_params]+\n"
                                      "cam0, , camera, PINHOLE, 640, 480, 500, 500, 320, 240\n"
                                      "cam1, , camera, SIMPLE_PINHOLE, 320, 240, 250, 160, 120\n"
                                      "imu, , accelerometer\n")
    rigs = rigs or ["rig, cam0, 1, 0, 0, 0, 0, 0, 0", f"rig, cam1, {C!r}, 0, 0, {S!r}, -0.5, 0, 0",
                    "rig, imu, 1, 0, 0, 0, 0, 0, 0"]
    (sdir / "rigs.txt").write_text(HEAD + "# rig_id, sensor_id, qw, qx, qy, qz, tx, ty, tz\n"
                                   + "".join(r + "\n" for r in rigs))
    (sdir / "trajectories.txt").write_text(HEAD + "# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz\n"
                                           "1000000, rig, 1, 0, 0, 0, 0, 0, 0\n"
                                           f"1100000, rig, {C!r}, 0, 0, {S!r}, 1, 2, 3\n"
                                           "1200000, rig, 1, 0, 0, 0, 0, 0, -4\n")
    (sdir / "records_camera.txt").write_text(HEAD + "# timestamp, device_id, image_path\n" + "".join(
        f"{t}, {c}, {c}/{t}.jpg\n" for t in (1000000, 1100000, 1200000) for c in ("cam0", "cam1")))
    return sdir


def test_rigs_txt_is_read_as_sensor_from_rig_with_intrinsics(tmp_path):
    rig = read_rig(write(tmp_path) / "rigs.txt")
    assert rig.format == "kapture" and rig.rig_id == "rig" and rig.camera_ids() == ["cam0", "cam1"]
    c1 = rig.cameras[1]
    # cam1_from_rig = [Rz(90) | (-0.5, 0, 0)]: rig_from_cam1 = Rz(-90), centre -Rz(-90)(-0.5, 0, 0) = (0, -0.5, 0)
    np.testing.assert_allclose(c1.q_rig_from_cam, [C, 0, 0, -S], atol=1e-15)
    np.testing.assert_allclose(c1.t_rig_from_cam, [0, -0.5, 0], atol=1e-15)
    assert (c1.model, c1.width, c1.height, c1.params) == ("SIMPLE_PINHOLE", 320, 240, (250.0, 160.0, 120.0))
    assert any("imu is a accelerometer" in n for n in rig.notes)


def test_rig_route_on_kapture_files_equals_lsi_convert_kapture(tmp_path):
    sdir = write(tmp_path / "k")
    res = lsi("convert", "rig", "--rig", sdir / "rigs.txt", "--trajectory", sdir / "trajectories.txt",
              "--images", sdir / "records_camera.txt", tmp_path / "rig", "-q")
    assert res.code == 0, res.err
    assert convert("kapture", tmp_path / "k", tmp_path / "kap").code == 0
    a, b = read_dataset(tmp_path / "rig"), read_dataset(tmp_path / "kap")
    qa, ta = pose_arrays(a.frames)
    qb, tb = pose_arrays(b.frames)
    ia = [i.split("/", 1)[1] for i in column_array(a.frames, "image_id").tolist()]
    ib = [i.split("/", 1)[1] for i in column_array(b.frames, "image_id").tolist()]
    order = [ib.index(i) for i in ia]
    assert len(ia) == 6
    np.testing.assert_allclose(ta, tb[order], atol=1e-12)
    np.testing.assert_allclose(qa, qb[order], atol=1e-12)
    assert a.frames.column("timestamp_us").to_pylist() == [int(i.split("/")[1]) for i in ia]
    assert a.frames.column("params").to_pylist() == [b.frames.column("params")[k].as_py() for k in order]


def test_two_rigs_or_unknown_members_are_refused(tmp_path):
    sdir = write(tmp_path / "a", ["rigA, cam0, 1, 0, 0, 0, 0, 0, 0", "rigB, cam1, 1, 0, 0, 0, 0, 0, 0"])
    before = snapshot(tmp_path / "a")
    res = lsi("convert", "rig", "--rig", sdir / "rigs.txt", "--trajectory", sdir / "trajectories.txt",
              "--images", sdir / "records_camera.txt", tmp_path / "out", "-q")
    assert_refused(res, "rigs.txt:3", "one rig")
    sdir = write(tmp_path / "b", ["rig, cam0, 1, 0, 0, 0, 0, 0, 0", "rig, camZ, 1, 0, 0, 0, 0, 0, 0"])
    res = lsi("convert", "rig", "--rig", sdir / "rigs.txt", "--trajectory", sdir / "trajectories.txt",
              "--images", sdir / "records_camera.txt", tmp_path / "out", "-q")
    assert_refused(res, "rigs.txt:4", "a sensor id of sensors.txt")
    assert not (tmp_path / "out").exists() and snapshot(tmp_path / "a") == before
