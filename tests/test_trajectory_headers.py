"""Trajectory files read by their header, by name, in every spelling in use; mislabelled or ambiguous files
refused, never read; timestamps that do not fit int64 nanoseconds and bytes that are not UTF-8 refused at
their line."""

from __future__ import annotations

import numpy as np
import pytest
from kit import assert_refused, convert, snapshot
from rig_fakes import S, camera, write_image_list, write_lsi_rig

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.ingest.readers.image_list import read_image_list
from lsi_tools.ingest.readers.trajectories import TRAJECTORY_FORMATS, read_trajectory

# Two poses, world_from_device: Rz(90) = (S, 0, 0, S) at (1, 2, 3) at 1 s; Rx(90) = (S, S, 0, 0) at (4, 5, 6)
# at 2 s. kapture stores device_from_world: Rz(-90) with -Rz(-90)(1, 2, 3) = -(2, -1, 3) = (-2, 1, -3), and
# Rx(-90) with -Rx(-90)(4, 5, 6) = -(4, 6, -5) = (-4, -6, 5)   [Rz(-90)(x, y, z) = (y, -x, z);
# Rx(-90)(x, y, z) = (x, z, -y)].
TIMES_NS = [1_000_000_000, 2_000_000_000]
Q = [(S, 0.0, 0.0, S), (S, S, 0.0, 0.0)]
C = [(1.0, 2.0, 3.0), (4.0, 5.0, 6.0)]
Q_KAPTURE = [(S, 0.0, 0.0, -S), (S, -S, 0.0, 0.0)]
T_KAPTURE = [(-2.0, 1.0, -3.0), (-4.0, -6.0, 5.0)]
EUROC_HEAD = ("#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], "
              "q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], "
              "b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], "
              "b_a_RS_S_z [m s^-2]")


def r(v: float) -> str:
    return repr(float(v))


def text_of(spelling: str) -> str:
    """The two poses above written the way each tool writes them (header, separator, order, time unit)."""
    rows = []
    for t, (w, x, y, z), (cx, cy, cz), (kw, kx, ky, kz), (tx, ty, tz) in zip(TIMES_NS, Q, C, Q_KAPTURE, T_KAPTURE,
                                                                             strict=True):
        s = t / 1e9
        rows.append({
            "tum": f"{r(s)} {r(cx)} {r(cy)} {r(cz)} {r(x)} {r(y)} {r(z)} {r(w)}",
            "euroc": f"{t},{r(cx)},{r(cy)},{r(cz)},{r(w)},{r(x)},{r(y)},{r(z)}," + ",".join(["0.1"] * 9),
            "4seasons": f"{t},{r(cx)},{r(cy)},{r(cz)},{r(x)},{r(y)},{r(z)},{r(w)},1.25,1,0",
            "kapture": f"{t // 1000}, rig, {r(kw)}, {r(kx)}, {r(ky)}, {r(kz)}, {r(tx)}, {r(ty)}, {r(tz)}",
            "lamar": f"{t // 1000}, rig, {r(w)}, {r(x)}, {r(y)}, {r(z)}, {r(cx)}, {r(cy)}, {r(cz)}",
            "plain": f"{r(s)} {r(cx)} {r(cy)} {r(cz)} {r(w)} {r(x)} {r(y)} {r(z)}",
            "plain-comma": f"{t},{r(cx)},{r(cy)},{r(cz)},{r(w)},{r(x)},{r(y)},{r(z)}",
            "shuffled": f"{r(w)} {r(cz)} {r(x)} {r(cy)} {r(y)} {r(cx)} {r(z)} {r(s)}",
            "prose": f"{r(s)} {r(cx)} {r(cy)} {r(cz)} {r(x)} {r(y)} {r(z)} {r(w)}",
        }[spelling])
    head = {"tum": "# timestamp tx ty tz qx qy qz qw",
            "euroc": EUROC_HEAD,
            "4seasons": "# timestamp_ns, tran_x, tran_y, tran_z, quat_x, quat_y, quat_z, quat_w, scale, "
                        "fusion_quality, v3",
            "kapture": "# kapture format: 1.1\n# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz",
            "lamar": "# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz, *covar",
            "plain": "# time x y z qw qx qy qz",   # w first, unlike TUM: the names decide
            "plain-comma": "timestamp_ns,x,y,z,qw,qx,qy,qz",   # a first line that is not numbers
            "shuffled": "# qw tz qx ty qy tx qz timestamp",
            "prose": "# world_from_rig of the trolley, TUM format: timestamp tx ty tz qx qy qz qw"}[spelling]
    return head + "\n" + "\n".join(rows) + "\n"


# spelling -> the formats that may read it (every other one must refuse it)
FITS = {"tum": {"tum"}, "euroc": {"euroc"}, "4seasons": {"4seasons"}, "kapture": {"kapture"}, "lamar": {"lamar"},
        "plain": {"tum"}, "plain-comma": {"euroc", "4seasons"}, "shuffled": {"tum"}, "prose": {"tum"}}


def check_poses(tr) -> None:
    assert tr.times_ns.tolist() == TIMES_NS
    np.testing.assert_allclose(tr.q_world_from_device, Q, atol=1e-15)
    np.testing.assert_allclose(tr.centre_world, C, atol=1e-15)


@pytest.mark.parametrize("spelling", sorted(FITS))
def test_each_header_spelling_is_read_by_name(tmp_path, spelling):
    p = tmp_path / "trajectory.txt"
    p.write_text(text_of(spelling))
    fits = FITS[spelling]
    if len(fits) == 1:
        tr = read_trajectory(p)                      # auto: the one format the header fits
        assert tr.format == next(iter(fits))
        check_poses(tr)
    for fmt in fits:
        check_poses(read_trajectory(p, fmt))
        assert read_trajectory(p, fmt).format == fmt


def test_4seasons_gnss_poses_w_last_not_euroc(tmp_path):
    # The case: commas like EuRoC, w last like TUM. Read by the header, Rz(90) stays Rz(90).
    p = tmp_path / "GNSSPoses.txt"
    p.write_text(text_of("4seasons"))
    tr = read_trajectory(p)
    assert tr.format == "4seasons" and "4seasons" in TRAJECTORY_FORMATS
    np.testing.assert_allclose(tr.q_world_from_device[0], [S, 0, 0, S], atol=1e-15)
    with pytest.raises(SourceLayoutError, match="--trajectory-format euroc") as e:
        read_trajectory(p, "euroc")
    assert e.value.line == 1 and "4seasons" in str(e.value)


@pytest.mark.parametrize("spelling", sorted(FITS))
@pytest.mark.parametrize("fmt", TRAJECTORY_FORMATS)
def test_every_mislabelled_file_is_refused(tmp_path, spelling, fmt):
    p = tmp_path / "trajectory.txt"
    p.write_text(text_of(spelling))
    if fmt in FITS[spelling]:
        check_poses(read_trajectory(p, fmt))
        return
    with pytest.raises(SourceLayoutError, match=f"--trajectory-format {fmt}") as e:
        read_trajectory(p, fmt)
    assert e.value.path == str(p)


@pytest.mark.parametrize("spelling", ["plain-comma", "kapture-no-line", "comma-no-header", "comma-11"])
def test_ambiguous_files_are_refused_with_the_candidates(tmp_path, spelling):
    p = tmp_path / "trajectory.txt"
    if spelling == "kapture-no-line":
        text, cands = text_of("kapture").split("\n", 1)[1], ("kapture", "lamar")
    elif spelling == "comma-no-header":
        text, cands = text_of("plain-comma").split("\n", 1)[1], ("euroc", "4seasons")
    elif spelling == "comma-11":
        text, cands = text_of("4seasons").split("\n", 1)[1], ("euroc", "4seasons")
    else:
        text, cands = text_of(spelling), ("euroc", "4seasons")
    p.write_text(text)
    with pytest.raises(SourceLayoutError, match="--trajectory-format") as e:
        read_trajectory(p)
    assert all(c in e.value.found for c in cands) and "does not say which" in e.value.found


def test_headerless_shapes_that_fit_one_format(tmp_path):
    p = tmp_path / "t.txt"
    p.write_text(text_of("tum").split("\n", 1)[1])           # blanks: only TUM
    check_poses(read_trajectory(p))
    p.write_text(text_of("euroc").split("\n", 1)[1])         # 17 comma columns: more than 4Seasons has
    check_poses(read_trajectory(p))
    p.write_text(text_of("4seasons").split("\n", 1)[1])      # named: read by position as that format
    check_poses(read_trajectory(p, "4seasons"))


@pytest.mark.parametrize("head, needle", [
    ("# timestamp tx ty tz qx qy qz", "no qw"),
    ("# timestamp tx ty tz qx qy qz qw qw", "'qw' twice"),
    ("timestamp tx ty tz qx qy qz qw extra", "expected 9 columns"),            # names 9 columns, rows have 8
    ("# timestamp_ns tx ty tz qx qy qz qw", "timestamps in ns"),      # TUM is seconds
    ("# timestamp [fortnights] tx ty tz qx qy qz qw", "a time unit"),
    ("time position orientation", "a header naming the time"),
])
def test_bad_headers_name_the_line(tmp_path, head, needle):
    p = tmp_path / "t.txt"
    p.write_text(head + "\n" + text_of("tum").split("\n", 1)[1])
    with pytest.raises(SourceLayoutError) as e:
        read_trajectory(p)
    assert needle in str(e.value) and e.value.line in (1, 2)


def rig_inputs(tmp_path, traj_text: str):
    src = tmp_path / "src"
    src.mkdir()
    traj = src / "trajectory.txt"
    traj.write_text(traj_text)
    return {"rig": write_lsi_rig(src / "rig.yaml", [camera("cam0")]), "trajectory": traj,
            "images": write_image_list(src / "images.txt", [(1.5, "cam0", "a.jpg")])}


def run_rig(tmp_path, paths, *extra):
    return convert("rig", "--rig", paths["rig"], "--trajectory", paths["trajectory"], "--images",
                   paths["images"], tmp_path / "out", "--max-gap-ms", "5000", *extra)


def test_cli_refuses_a_mislabelled_file_in_one_line_and_writes_nothing(tmp_path):
    paths = rig_inputs(tmp_path, text_of("4seasons"))
    before = snapshot(tmp_path / "src")
    assert_refused(run_rig(tmp_path, paths, "--trajectory-format", "euroc"), f"{paths['trajectory']}:1",
                   "--trajectory-format euroc", "4seasons")
    assert not (tmp_path / "out").exists() and snapshot(tmp_path / "src") == before
    assert run_rig(tmp_path, paths).code == 0                      # auto: read as 4seasons, by the header


@pytest.mark.parametrize("row, needle", [
    ("1e30 0 0 0 0 0 0 1", "'1e30'"),
    ("1e999999 0 0 0 0 0 0 1", "'1e999999'"),
    ("-99999999999.5 0 0 0 0 0 0 1", "'-99999999999.5'"),
    ("99999999999 0 0 0 0 0 0 1", "'99999999999'"),               # fits the fast path's int64, not as ns
])
def test_tum_timestamps_beyond_int64_ns_are_refused_at_the_line(tmp_path, row, needle):
    paths = rig_inputs(tmp_path, "# timestamp tx ty tz qx qy qz qw\n1.0 0 0 0 0 0 0 1\n" + row + "\n")
    assert_refused(run_rig(tmp_path, paths), f"{paths['trajectory']}:3", "int64", needle)
    assert not (tmp_path / "out").exists()


def test_integer_timestamps_beyond_int64_are_refused_at_the_line(tmp_path):
    p = tmp_path / "data.csv"
    p.write_text(EUROC_HEAD + "\n1," + ",".join(["0"] * 4) + ",1,0,0,0" + ",0" * 8 + "\n"
                 "99999999999999999999,0,0,0,1,0,0,0" + ",0" * 9 + "\n")
    with pytest.raises(SourceLayoutError, match="int64") as e:
        read_trajectory(p)
    assert e.value.line == 3
    # kapture microseconds that fit int64 but not once turned into nanoseconds
    p = tmp_path / "trajectories.txt"
    p.write_text("# kapture format: 1.1\n1, rig, 1, 0, 0, 0, 0, 0, 0\n9000000000000000000, rig, 1, 0, 0, 0, 0, 0, 0\n")
    with pytest.raises(SourceLayoutError, match="int64 nanosecond") as e:
        read_trajectory(p)
    assert e.value.line == 3


@pytest.mark.parametrize("sep", [" ", "  "])   # the fast path and the line-by-line path
def test_image_list_timestamps_beyond_int64_ns_are_refused(tmp_path, sep):
    p = tmp_path / "images.txt"
    p.write_text(f"1.0{sep}cam0 a.jpg\n1e30{sep}cam0 b.jpg\n")
    with pytest.raises(SourceLayoutError, match="int64") as e:
        read_image_list(p)
    assert e.value.line == 2


@pytest.mark.parametrize("where", ["data", "comment", "path"])
@pytest.mark.parametrize("sep", [" ", "  "])
def test_bytes_that_are_not_utf8_are_refused_at_their_line(tmp_path, where, sep):
    p = tmp_path / "images.txt"
    body = [b"# images", f"1.0{sep}cam0 a.jpg".encode(), f"2.0{sep}cam0 b.jpg".encode()]
    if where == "data":
        body[2] = body[2].replace(b"2.0", b"2.\xff")
    elif where == "comment":
        body[0] += b" \xe9t\xe9"
    else:
        body[2] = body[2].replace(b"b.jpg", b"caf\xe9.jpg")
    p.write_bytes(b"\n".join(body) + b"\n")
    with pytest.raises(SourceLayoutError, match="UTF-8") as e:
        read_image_list(p)
    assert e.value.line == (1 if where == "comment" else 3)


def test_trajectory_byte_that_is_not_utf8_exits_1(tmp_path):
    paths = rig_inputs(tmp_path, "")
    paths["trajectory"].write_bytes(b"# timestamp tx ty tz qx qy qz qw\n1.0 0 0 0 0 0 0 1\n2.0 0 0 0 \xff 0 0 1\n")
    assert_refused(run_rig(tmp_path, paths), f"{paths['trajectory']}:3", "UTF-8", "0xff")


def test_lamar_rows_with_covariance_and_4seasons_rows_with_blanks(tmp_path):
    p = tmp_path / "trajectories.txt"
    lines = text_of("lamar").splitlines()
    p.write_text("\n".join([lines[0]] + [row + ", " + ", ".join(["0.0"] * 36) for row in lines[1:]]) + "\n")
    tr = read_trajectory(p)
    assert tr.format == "lamar" and tr.device_id == "rig"
    check_poses(tr)
    p = tmp_path / "GNSSPoses.txt"
    p.write_text(text_of("4seasons").replace(",", ", "))
    check_poses(read_trajectory(p))


def test_prose_comments_are_not_headers(tmp_path):
    # Comment lines that name fewer than four pose columns are prose, whatever they repeat; the header is
    # the one nearest the data.
    p = tmp_path / "t.txt"
    p.write_text("# moved along x, then x again, for t seconds\n# exported by some tool: v1.2\n" + text_of("tum"))
    tr = read_trajectory(p)
    assert tr.format == "tum"
    check_poses(tr)
