"""Odd names and broken output streams: one line, no traceback, never a wrong message.

- an argument holding bytes that are not UTF-8 (``$'out\\xff'``): refused (exit 2), printed escaped;
- control characters in a name (a terminal escape sequence) are printed as ``\\x1b``, never sent raw;
- stdout on a full disk (``> /dev/full``): "stdout: No space left on device", exit 1 (was "while writing False");
- stdout closed by its reader (``| head -1``): quiet, exit 141 like any Unix filter killed by SIGPIPE.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hostile_kit import assert_one_line, run_cli


def _csv(tmp_path: Path) -> Path:
    src = tmp_path / "src" / "poses.csv"
    src.parent.mkdir()
    src.write_text("image,qw,qx,qy,qz,cx,cy,cz\na.png,1,0,0,0,0,0,0\nb.png,1,0,0,0,1,0,0\n")
    return src


@pytest.mark.parametrize("where", ["out", "src", "option"])
def test_an_argument_that_is_not_utf8_is_refused_in_one_line(tmp_path, where):
    src = _csv(tmp_path)
    out = bytes(tmp_path / "out") + b"\xff"
    args = {"out": [b"convert", b"csv", bytes(src), out],
            "src": [b"convert", b"csv", bytes(src) + b"\xfe", bytes(tmp_path / "o")],
            "option": [b"convert", b"csv", bytes(src), bytes(tmp_path / "o"), b"--scene", b"s\xfa"]}[where]
    res = run_cli(*args, "--rotation", "world_from_cam", "-q")
    assert_one_line(res, "not UTF-8", code=2)
    assert "\\x" in res.err  # the byte shown escaped
    assert not os.path.lexists(out) and os.listdir(tmp_path) == ["src"]


def test_a_non_utf8_byte_in_a_bad_choice_is_echoed_escaped(tmp_path):
    res = run_cli("export", tmp_path, "--format", b"tum\xff", tmp_path / "e")
    assert_one_line(res, code=2)


def test_control_characters_in_a_name_are_not_sent_to_the_terminal(tmp_path):
    src = _csv(tmp_path)
    out = tmp_path / "o\x1b[31mred"
    res = run_cli("convert", "csv", src, out, "--rotation", "world_from_cam")
    assert res.code == 0, res.err
    assert "\x1b[31m" not in res.err + res.out and "\\x1b[31m" in res.err + res.out
    res = run_cli("convert", "csv", src, out, "--rotation", "world_from_cam")  # exists: refused, one line
    assert_one_line(res, "\\x1b[31mred", code=1)
    assert "\x1b" not in res.err


def _schema(stdout, *extra: str) -> subprocess.CompletedProcess:  # type: ignore[no-untyped-def]
    return subprocess.run([sys.executable, "-m", "lsi_tools.cli", "schema", *extra], stdout=stdout,
                          stderr=subprocess.PIPE, text=True, timeout=60)


@pytest.mark.parametrize("extra", [(), ("--json",)])
def test_stdout_on_a_full_disk_is_one_line_naming_stdout(extra):
    with open("/dev/full", "w") as full:
        res = _schema(full, *extra)
    assert res.returncode == 1, res.stderr
    assert res.stderr.strip() == "error: stdout: No space left on device", res.stderr


@pytest.mark.parametrize("extra", [(), ("--json",)])
def test_stdout_closed_by_its_reader_exits_quietly(extra):
    r, w = os.pipe()
    os.close(r)  # the reader has gone before the first byte (`lsi schema | head -0`)
    with os.fdopen(w, "w") as pipe:
        res = _schema(pipe, *extra)
    assert res.returncode == 141 and res.stderr == "", res.stderr


def test_head_reads_one_line_and_lsi_stays_quiet():
    p = subprocess.run(f"{sys.executable} -m lsi_tools.cli schema --json | head -c1 >/dev/null; "
                       "echo ${PIPESTATUS[0]}", shell=True, executable="/bin/bash", capture_output=True, text=True,
                       timeout=60, env={**os.environ})
    assert p.stderr == "" and p.stdout.strip() in ("0", "141"), p.stderr
