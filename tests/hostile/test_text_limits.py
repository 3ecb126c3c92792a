"""Issue 21 (4, minor): text and XML sources are bounded before they are read (file size by fstat, the longest
line by a streaming scan), and an input that is not a regular file (FIFO, device, socket) is refused by name
without blocking. Bombs are sparse files: gigabytes of NULs that take no disk."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest
from hostile_kit import assert_one_line, run_cli
from navvis_fakes import tiny_release
from rig_fakes import camera, two_sample_capture

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.ingest.readers.image_list import read_image_list
from lsi_tools.ingest.readers.text import optional_file, read_all, read_text
from lsi_tools.ingest.readers.trajectories import read_trajectory


def _sparse(path: Path, head: bytes, size: int) -> Path:
    with open(path, "wb") as f:
        f.write(head)
        f.truncate(size)
    return path


def _convert_rig(tmp_path: Path, **env: str):  # type: ignore[no-untyped-def]
    paths = two_sample_capture(tmp_path / "src", [camera("cam0")], [(0.5, "cam0", "a.jpg")])
    return paths, lambda: run_cli("convert", "rig", "--rig", paths["rig"], "--trajectory", paths["trajectory"],
                                  "--images", paths["images"], tmp_path / "out", "-q", env=env, timeout=60)


def test_two_gigabyte_one_line_trajectory_refused_in_bounded_memory(tmp_path: Path) -> None:
    paths, run = _convert_rig(tmp_path)
    _sparse(paths["trajectory"], b"# timestamp tx ty tz qx qy qz qw\n0.0 0 0 0 0 0 0 1\n", 2 << 30)
    res = run()
    assert_one_line(res, "trajectory.txt:3", "lines of at most", "LSI_LIMIT_LINE_BYTES")
    assert res.peak_mb < 1024, res.peak_mb
    assert res.wall_s < 30, res.wall_s


def test_two_gigabyte_one_line_image_list_refused_in_bounded_memory(tmp_path: Path) -> None:
    paths, run = _convert_rig(tmp_path)
    _sparse(paths["images"], b"", 2 << 30)
    res = run()
    assert_one_line(res, "images.txt:1", "lines of at most")
    assert res.peak_mb < 1024, res.peak_mb


def test_two_gigabyte_navvis_xml_refused_by_size(tmp_path: Path) -> None:
    """Was an OverflowError traceback from the XML parser."""
    src = tiny_release(tmp_path / "src")
    poses = next((src / "poses").glob("*_poses.xml"))
    _sparse(poses, b"<poses>", 2 << 30)
    res = run_cli("convert", "navvis-indoor", src, tmp_path / "out", "-q", timeout=60)
    assert_one_line(res, poses.name, "LSI_LIMIT_XML_BYTES")
    assert res.peak_mb < 1024, res.peak_mb
    _sparse(src / "geo-reference.xml", b"<bundle>", 2 << 30)
    res = run_cli("convert", "navvis-indoor", src, tmp_path / "out", "-q", timeout=60)
    assert_one_line(res, "geo-reference.xml", "LSI_LIMIT_XML_BYTES")
    assert res.peak_mb < 1024, res.peak_mb


def test_line_limit_names_the_first_long_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LSI_LIMIT_LINE_BYTES", "64")
    p = tmp_path / "traj.txt"
    good = b"1.0 0 0 0 0 0 0 1\n"
    p.write_bytes(good + b"2.0 0 0 0 0 0 0 1" + b" " * 60 + b"\n" + good)
    with pytest.raises(SourceLayoutError, match=r"traj.txt:2: .*64 bytes"):
        read_trajectory(p, "tum")
    for body in (good * 3 + b"x" * 65, b"x" * 65 + b"\n", good + b"\r" + b"y" * 70):  # last line, first, CR ends
        p.write_bytes(body)
        with pytest.raises(SourceLayoutError, match="lines of at most 64"):
            read_text(p, "t")
    p.write_bytes(good + b"z" * 64 + b"\n" + good)  # exactly at the limit: fine
    assert read_text(p, "t").count(b"\n") == 3


def test_line_scan_streams_large_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A file above the in-memory threshold is scanned in chunks; a long line across a chunk boundary, and one
    far into the file, are found with the right line number."""
    import lsi_tools.ingest.readers.text as text

    monkeypatch.setattr(text, "_SCAN_FIRST", 1000)
    monkeypatch.setattr(text, "_SCAN_CHUNK", 4096)
    monkeypatch.setenv("LSI_LIMIT_LINE_BYTES", "100")
    line = b"0123456789" * 5 + b"\n"
    p = tmp_path / "big.txt"
    for n_before in (0, 80, 81, 400):
        p.write_bytes(line * n_before + b"a" * 101 + b"\n" + line * 50)
        with pytest.raises(SourceLayoutError, match=rf"big.txt:{n_before + 1}:"):
            read_text(p, "t")
    p.write_bytes(line * 500 + b"b" * 100)
    assert len(read_text(p, "t")) == 500 * 51 + 100


def test_text_bytes_refused_by_stat(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LSI_LIMIT_TEXT_BYTES", "1000")
    p = _sparse(tmp_path / "images.txt", b"", 1001)
    with pytest.raises(SourceLayoutError, match=r"images.txt: .*1,001 bytes.*LSI_LIMIT_TEXT_BYTES"):
        read_image_list(p)


@pytest.mark.parametrize("which", ["trajectory", "images"])
def test_fifo_input_refused_by_name_without_blocking(tmp_path: Path, which: str) -> None:
    paths, run = _convert_rig(tmp_path)
    paths[which].unlink()
    os.mkfifo(paths[which])
    res = run()  # a FIFO nobody writes: the old open() would wait forever (run_cli times out at 60 s)
    assert_one_line(res, paths[which].name, "FIFO")
    assert res.wall_s < 30


def test_devices_and_sockets_refused(tmp_path: Path) -> None:
    for dev, name in (("/dev/zero", "character device"), ("/dev/null", "character device")):
        with pytest.raises(SourceLayoutError, match=name):
            read_trajectory(Path(dev), "tum")
        with pytest.raises(SourceLayoutError, match=name):
            read_all([dev])
    sock_path = tmp_path / "s.sock"
    s = socket.socket(socket.AF_UNIX)
    try:
        s.bind(str(sock_path))
        with pytest.raises(SourceLayoutError, match="socket"):
            read_text(sock_path, "t")
        with pytest.raises(SourceLayoutError, match="socket"):
            optional_file(sock_path)
    finally:
        s.close()
    fifo = tmp_path / "f"
    os.mkfifo(fifo)
    with pytest.raises(SourceLayoutError, match="FIFO"):
        optional_file(fifo)
    with pytest.raises(SourceLayoutError, match="no such file"):
        read_text(tmp_path / "absent.txt", "t")
