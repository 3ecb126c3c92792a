"""Every bad input the rig route's readers refuse, through ``lsi convert rig``: exit 1, one line naming the
file and line, the inputs untouched and nothing written."""

from __future__ import annotations

import pytest
import yaml
from kit import assert_refused, convert, snapshot
from rig_fakes import camera, kalibr_cam, kalibr_camchain, two_sample_capture, write_georef

EYE = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
UTM = {"crs": "EPSG:32632", "crs_from_world": {"scale": 1.0, "q_wxyz": [1, 0, 0, 0], "t": [690000.0, 5330000.0, 0.0]}}


def _kalibr(paths, doc):
    kalibr_camchain(paths["rig"], doc)


def _lines(path, needle):
    return [i for i, s in enumerate(path.read_bytes().splitlines(), 1) if needle.encode() in s][0]


# case -> (what to do to a valid capture, the file it blames, a text on the blamed line (or a line number),
#          a needle of the message)
CASES = {
    "trajectory-mislabelled": ("traj", b"# timestamp_ns, tran_x, tran_y, tran_z, quat_x, quat_y, quat_z, quat_w\n"
                               b"0,0,0,0,0,0,0,1\n1000000000,2,0,0,0,0,0,1\n", 1, "it fits 4seasons",
                               ("--trajectory-format", "euroc")),
    "trajectory-ambiguous": ("traj", b"0,0,0,0,1,0,0,0\n1000000000,2,0,0,1,0,0,0\n", 1, "fits euroc", ()),
    "trajectory-header-incomplete": ("traj", b"# timestamp tx ty tz qx qy qz\n0 0 0 0 0 0 0 1\n", 1, "no qw", ()),
    "trajectory-1e999999": ("traj", b"0 0 0 0 0 0 0 1\n1e999999 2 0 0 0 0 0 1\n", 2, "int64", ()),
    "trajectory-kapture-us-overflow": ("traj", b"# kapture format: 1.1\n0, rig, 1, 0, 0, 0, 0, 0, 0\n"
                                       b"9223372036854776, rig, 1, 0, 0, 0, 0, 0, 0\n", 3, "int64 nanosecond", ()),
    "trajectory-not-utf8": ("traj", b"# t\xe9 tx\n0 0 0 0 0 0 0 1\n", 1, "UTF-8", ()),
    "images-1e30": ("images", b"0.5 cam0 a.jpg\n1e30 cam0 b.jpg\n", 2, "int64", ()),
    "images-not-utf8": ("images", b"0.5 cam0 a.jpg\n0.6 cam0 caf\xe9.jpg\n", 2, "UTF-8", ()),
    "kalibr-nan": ("kalibr", {"cam0": kalibr_cam(t_cam_imu=[[1.0, 0, 0, float("nan")], *EYE[1:]])}, "- [1.0",
                   "finite", ()),
    "kalibr-unknown-pair": ("kalibr", {"cam0": kalibr_cam(), "T_cam1_cam0": EYE}, "T_cam1_cam0",
                            "T_camN_camM between two cameras", ()),
    "kalibr-frame-camera-missing": ("kalibr", {"cam0": kalibr_cam()}, 1, "camera cam4 (--rig-frame cam4)",
                                    ("--rig-frame", "cam4")),
    "kalibr-no-chain": ("kalibr", {"cam0": kalibr_cam(), "cam1": kalibr_cam()}, "cam1:", "cam1.T_cn_cnm1", ()),
    "georef-geographic": ("georef", {**UTM, "crs": "EPSG:4326"}, "crs:", "a geographic CRS (degrees)", ()),
    "georef-inf-scale": ("georef", {**UTM, "crs_from_world": {**UTM["crs_from_world"], "scale": float("inf")}},
                         "scale:", "finite", ()),
    "georef-ecef-geoid": ("georef", {**UTM, "crs": "EPSG:4978", "vertical_datum": "EGM2008"}, "vertical_datum",
                          "ellipsoidal vertical datum", ()),
    "georef-nan-point": ("georef", {"crs": "EPSG:32632", "control_points": [
        {"world": [0, 0, 0], "crs": [690000.0, 5330000.0, 0.0]},
        {"world": [1, 0, 0], "crs": [690001.0, 5330000.0, 0.0]},
        {"world": [0, 1, float("nan")], "crs": [690000.0, 5330001.0, 0.0]}]}, ".nan", "finite", ()),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_is_refused_in_one_line_naming_file_and_line(tmp_path, case):
    kind, content, where, needle, extra = CASES[case]
    src = tmp_path / "src"
    paths = two_sample_capture(src, [camera("cam0")], [(0.5, "cam0", "a.jpg")])
    if kind == "traj":
        paths["trajectory"].write_bytes(content)
        blamed = paths["trajectory"]
    elif kind == "images":
        paths["images"].write_bytes(content)
        blamed = paths["images"]
    elif kind == "kalibr":
        paths["rig"] = src / "camchain.yaml"
        _kalibr(paths, content)
        blamed = paths["rig"]
    else:
        paths["georef"] = src / "georef.yaml"
        paths["georef"].write_text(yaml.safe_dump(content, sort_keys=False, default_flow_style=None))
        blamed = paths["georef"]
        extra = (*extra, "--georef", blamed)
    line = where if isinstance(where, int) else _lines(blamed, where)
    before = snapshot(src)
    res = convert("rig", "--rig", paths["rig"], "--trajectory", paths["trajectory"], "--images", paths["images"],
                  tmp_path / "out", "--max-gap-ms", "5000", *extra)
    assert_refused(res, f"{blamed}:{line}:", needle)
    assert snapshot(src) == before and not (tmp_path / "out").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["src"]


def test_the_valid_capture_these_cases_start_from_converts(tmp_path):
    paths = two_sample_capture(tmp_path / "src", [camera("cam0")], [(0.5, "cam0", "a.jpg")])
    write_georef(tmp_path / "src" / "g.yaml", UTM)
    res = convert("rig", "--rig", paths["rig"], "--trajectory", paths["trajectory"], "--images", paths["images"],
                  tmp_path / "out", "--max-gap-ms", "5000", "--georef", tmp_path / "src" / "g.yaml")
    assert res.code == 0, res.err
