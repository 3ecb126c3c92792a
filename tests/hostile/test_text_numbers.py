"""Issue 21 (2, 7): exact numbers or a refusal. One grammar (core.numbers) on the whole token, in the fast
(pyarrow / numpy) and the slow (line by line) path alike; scientific notation read exactly, never cut; no
underscores, no digits of other scripts, no Unicode spaces as separators; one BOM rule."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hostile_kit import assert_one_line, run_cli
from rig_fakes import camera, two_sample_capture, write_image_list

from lsi_tools.core import numbers
from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.ingest.readers import text_table as tt
from lsi_tools.ingest.readers.image_list import read_image_list
from lsi_tools.ingest.readers.navvis_xml import read_poses
from lsi_tools.ingest.readers.nvm import read_nvm
from lsi_tools.ingest.readers.text import matrix_files
from lsi_tools.ingest.readers.trajectories import read_trajectory
from lsi_tools.ingest.sevenscenes import read_split_file

TRICKY = ["1", "+1", "-1", "1.", ".5", "-.5", "+.5", "007", "-0", "1e5", "1E5", "1e+05", "1.5e-3", "1.0e+000",
          "1.006993000000000000e+02", "100.6993000000JUNK", "100.69930000001", "100.699300000049999",
          "100.6993000005", "12345678901.5", "9223372035.1", "9223372037", "9223372036854775807",
          "9223372036854775808", "-9223372036854775808", "1" * 30, "1e400", "1e-400", "1e", "e5", "--1", "+-1",
          "1.5.6", "1_0", "1_000.5", "１２", "١", "1\u00a0", "0x10", "0X1f", "1d5", "inf", "-inf", "+inf",
          "Infinity", "INF", "nan", "NaN", "-nan", "NA", "null", "N/A", "true", "$1", "", "1,5"]


def _slow(data: bytes, kinds: str) -> list | None:
    try:
        return [c.tolist() for c in tt._slow_table(Path("t.txt"), data, kinds, " ", "w", extra_ok=False)]
    except SourceLayoutError:
        return None


def _same(a: list, b: list) -> bool:
    return all(x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
               for ca, cb in zip(a, b, strict=True) for x, y in zip(ca, cb, strict=True))


@pytest.mark.parametrize("kind", ["f", "i", "t"])
def test_fast_path_accepts_only_what_the_slow_path_accepts_with_the_same_values(kind: str) -> None:
    """Byte for byte on tricky tokens, alone and next to a good row: whatever pyarrow reads (hex ints, 'inf',
    a cut fraction), the fast path returns only what the line reader returns."""
    checked = 0
    for tok in TRICKY:
        for data in (f"{tok}\n".encode(), f"1\n{tok}\n2\n".encode(), f"{tok} 5\n".encode()):
            kinds = kind + ("f" if data.endswith(b" 5\n") else "")
            slow = _slow(data, kinds)
            fast = tt._fast_table(data, kinds, " ")
            fast = None if fast is None else [c.tolist() for c in fast]
            if slow is None:
                assert fast is None, (tok, kind, fast)
            elif fast is not None:
                assert _same(fast, slow), (tok, kind, fast, slow)
            checked += 1
    assert checked == 3 * len(TRICKY)


def test_grammar_per_kind() -> None:
    assert numbers.to_ns("1.006993000000000000e+02") == 100_699_300_000
    assert numbers.to_ns("100.6993000005") == 100_699_300_001 and numbers.to_ns("-0.0000000005") == -1
    for bad in ("1_0", "１２", " 1", "Infinity", "nan", "0x10", "1\u00a0", "٣"):
        for fn in (numbers.to_float, numbers.to_int, numbers.to_ns):
            with pytest.raises(ValueError):
                fn(bad)
    with pytest.raises(OverflowError):
        numbers.to_int("9" * 5000)  # no int() digit-limit ValueError traceback
    with pytest.raises(OverflowError):
        numbers.to_ns("1e99999999999999")
    assert numbers.to_ns("1e-99999999999999") == 0 and numbers.to_int("0" * 5000 + "7") == 7


def test_tum_savetxt_times_read_exactly_and_junk_refused(tmp_path: Path) -> None:
    """numpy savetxt's %.18e: read to the nanosecond (was cut to 1.006993 s); junk after the digits refused."""
    rows = "".join(f"{t} 0 0 0 0 0 0 1\n" for t in (f"{100.6993:.18e}", f"{100.7993:.18e}", "1.000000000123456789e+09"))
    p = tmp_path / "traj.txt"
    p.write_text(rows)
    assert read_trajectory(p, "tum").times_ns.tolist() == [100_699_300_000, 100_799_300_000, 1_000_000_000_123_456_789]
    for junk in ("100.6993000000JUNK", "100.69930000001x", "1_00.5", "１００.5", "100.5\u3000"):
        p.write_text(f"99.0 0 0 0 0 0 0 1\n{junk} 0 0 0 0 0 0 1\n")
        with pytest.raises(SourceLayoutError, match=r"traj.txt:2"):
            read_trajectory(p, "tum")


def test_savetxt_capture_converts_with_exact_times(tmp_path: Path) -> None:
    """The issue's case end to end: a trajectory and an image list written with %.18e convert, and the image
    at 100.6993 s gets the pose at 100.6993 s (not 1.006993 s)."""
    cams = [camera("cam0")]
    paths = two_sample_capture(tmp_path / "src", cams, [(100.6993, "cam0", "a.jpg")],
                               traj=[(100.6, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)),
                                     (100.8, (2.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))])
    paths["trajectory"].write_text("".join(f"{t:.18e} {x:.18e} 0 0 0 0 0 1\n" for t, x in ((100.6, 0), (100.8, 2))))
    paths["images"].write_text(f"{100.6993:.18e} cam0 a.jpg\n")
    res = run_cli("convert", "rig", "--rig", paths["rig"], "--trajectory", paths["trajectory"], "--images",
                  paths["images"], tmp_path / "out", "-q")
    assert res.code == 0, res.err
    import pyarrow.parquet as pq
    t = pq.read_table(tmp_path / "out" / "frames.parquet")
    x = t.column("world_from_cam_t").to_pylist()[0][0]
    assert abs(x - 2 * 0.0993 / 0.2) < 1e-6 and t.column("timestamp_us").to_pylist() == [100_699_300]


@pytest.mark.parametrize("bad", ["1_000.5", "１２.5", "1.5\u00a0", "0x10", "1e400"])
def test_navvis_poses_refuse_python_only_numbers_in_both_tiers(tmp_path: Path, bad: str) -> None:
    pose = ("<pose><id>00000-cam0</id><translation><x>{x}</x><y>0</y><z>0</z></translation><rotation><w>1</w>"
            "<x>0</x><y>0</y><z>0</z></rotation></pose>")
    for extra in ("", "<!-- slow tier -->"):
        p = tmp_path / "s_poses.xml"
        p.write_bytes(f'<?xml version="1.0" encoding="UTF-8"?>\n<poses>{extra}{pose.format(x=bad)}</poses>'.encode())
        with pytest.raises(SourceLayoutError, match=r"pose\[0\]") as e:
            read_poses(p)
        assert "number" in str(e.value)


def test_seven_scenes_split_with_400_digits_is_one_line(tmp_path: Path) -> None:
    p = tmp_path / "TrainSplit.txt"
    for line in ("sequence" + "9" * 400, "sequence١", "sequence 1"):
        p.write_text(line + "\n")
        with pytest.raises(SourceLayoutError, match="TrainSplit.txt:1"):
            read_split_file(p)


def test_nvm_count_and_numbers(tmp_path: Path) -> None:
    p = tmp_path / "m.nvm"
    p.write_text("NVM_V3\n\n" + "9" * 5000 + "\n")
    with pytest.raises(SourceLayoutError, match="m.nvm:3"):
        read_nvm(p)
    row = "a.jpg 500 1 0 0 0 0 0 0 {r} 0\n"
    for bad in ("1_0", "１"):
        p.write_text("NVM_V3\n\n1\n" + row.format(r=bad))
        with pytest.raises(SourceLayoutError, match="m.nvm:4"):
            read_nvm(p)


def test_matrix_files_refuse_other_digits_and_unicode_spaces() -> None:
    good = b"1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n"
    assert matrix_files([good], ["p"], 4, 4).shape == (1, 4, 4)
    for bad in (good.replace(b"0 1 0 0", "0 １ 0 0".encode()), good.replace(b"0 1 0 0", "0\u30001 0 0".encode()),
                good.replace(b"0 1 0 0", b"0 1_0 0 0")):
        with pytest.raises(SourceLayoutError, match="p:2"):
            matrix_files([bad], ["p"], 4, 4)


def test_unicode_space_is_no_separator_in_tables(tmp_path: Path) -> None:
    p = tmp_path / "traj.txt"
    p.write_text("1.0 0 0 0 0 0 0 1\n2.0\u00a00 0 0 0 0 0 1\n")
    with pytest.raises(SourceLayoutError, match="traj.txt:2"):
        read_trajectory(p, "tum")


def test_one_bom_rule_strip_at_start_everywhere(tmp_path: Path) -> None:
    """A BOM at the start is dropped by every text reader (images.txt refused it, trajectories did not);
    U+FEFF anywhere else is refused where a number is expected."""
    traj = tmp_path / "traj.txt"
    traj.write_bytes(b"\xef\xbb\xbf1.5 0 0 0 0 0 0 1\n2.5 0 0 0 0 0 0 1\n")
    assert read_trajectory(traj, "tum").times_ns.tolist() == [1_500_000_000, 2_500_000_000]
    traj.write_bytes(b"\xef\xbb\xbf# timestamp tx ty tz qx qy qz qw\n1.5 0 0 0 0 0 0 1\n")
    assert read_trajectory(traj).times_ns.tolist() == [1_500_000_000]
    imgs = write_image_list(tmp_path / "images.txt", [(1.5, "cam0", "a.jpg")])
    imgs.write_bytes(b"\xef\xbb\xbf" + imgs.read_bytes())
    assert read_image_list(imgs).times_ns.tolist() == [1_500_000_000]
    imgs.write_bytes(b"1.5 cam0 a.jpg\n\xef\xbb\xbf2.5 cam0 b.jpg\n")
    with pytest.raises(SourceLayoutError, match="images.txt:2"):
        read_image_list(imgs)
    assert np.array_equal(matrix_files([b"\xef\xbb\xbf1 2\n"], ["m"], 1, 2), [[[1.0, 2.0]]])


def test_cli_refuses_underscore_number_in_one_line(tmp_path: Path) -> None:
    paths = two_sample_capture(tmp_path / "src", [camera("cam0")], [(0.5, "cam0", "a.jpg")])
    paths["trajectory"].write_text("0.0 0 0 0 0 0 0 1\n1.0 1_000.5 0 0 0 0 0 1\n")
    res = run_cli("convert", "rig", "--rig", paths["rig"], "--trajectory", paths["trajectory"], "--images",
                  paths["images"], tmp_path / "out", "-q")
    assert_one_line(res, "trajectory.txt:2")
    assert not (tmp_path / "out").exists()


def test_options_read_the_same_grammar() -> None:
    """core.values (argparse types) go through core.numbers too: '--max-gap-ms 1_0' is not 10."""
    import argparse

    from lsi_tools.core.values import finite_float, int_in

    assert finite_float("1.5") == 1.5 and int_in(0)("12") == 12
    for bad in ("1_0", "１", "inf", "0x10"):
        with pytest.raises(argparse.ArgumentTypeError):
            finite_float(bad)
    for bad in ("1_0", "١", "9" * 5000):
        with pytest.raises(argparse.ArgumentTypeError):
            int_in(0)(bad)
