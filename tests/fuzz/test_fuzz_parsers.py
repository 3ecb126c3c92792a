"""Byte-mutation fuzzing of every parser through the real command line (issue 13).

Each case starts from a VALID input tree (``targets.py``), applies one to four byte mutations to one file
(flip a bit, insert or overwrite with a telling byte string, delete, truncate, duplicate a line, replace a
number with nan/1e999/-0/huge, put a BOM in front) and runs ``lsi_tools.cli.main`` on it. The contract:
exit 0 or 1 (2 for usage), never an exception escaping ``main``, no traceback printed, the input tree
byte-identical after the run, and no OUT left behind by a failed conversion.

``EXAMPLES`` cases per parser by default, derandomized (the same cases on every run, so CI is
deterministic); ``pytest tests/fuzz --fuzz-long`` runs ``LONG_FACTOR`` times as many with a random seed
(hypothesis keeps failing cases in ``.hypothesis/`` and replays them first next time). Every crash found in
a parser gets fixed and a plain regression row in ``tests/bad_inputs/``; parsers owned elsewhere whose
crash is not fixed yet are marked ``xfail(strict=False)`` in ``OTHERS`` with the crash named.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from kit import lsi, snapshot
from targets import OUT, TARGETS, Target

from lsi_tools import cli

EXAMPLES = 200  # per parser in the default run; --fuzz-long multiplies this by LONG_FACTOR
LONG_FACTOR = 20

# Byte strings that parsers trip over: encodings, line ends, separators, markup, YAML tags, path tricks.
TOKENS = [b"\x00", b"\xff", b"\xfe\xff", b"\xc3", b"\xed\xa0\x80", b"\n", b"\r\n", b"\r", b" ", b"\t", b"\x0c",
          b"\x1c", b"\xc2\x85", "\u2028".encode(), b"\xef\xbb\xbf", b"<", b">", b"&", b"&amp;", b"&#0;", b"<!--",
          b"]]>", b'<?xml version="1.0" encoding="foo"?>', b'"', b"'", b"/", b"../", b"\\", b"-", b".", b"e",
          b"#", b",", b":", b"[", b"]", b"{", b"}", b"*a", b"&a", b"!!python/object:os.system", b"~", b"null",
          b"0", b"9" * 25, b"-1", b"nan", b"1e999"]
NUMBERS = [b"nan", b"NaN", b"inf", b"-inf", b"1e999", b"-1e999", b"-0", b"0", b"0.0", b"1e308", b"-1e308",
           b"1e30", b"9.3e18", b"99999999999999999999999", b"1e-320", b"0x10", b"1_0", b"", b"-", b"1.5.5",
           "\u0661".encode(), b"+1", b"1e", b"-1"]
KINDS = ["flip", "insert", "overwrite", "delete", "truncate", "dup_line", "number", "bom"]
_NUMBER_RE = re.compile(rb"-?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?")

MUTATIONS = st.lists(st.tuples(st.sampled_from(KINDS), st.integers(0, 1 << 20), st.integers(0, 1 << 20),
                               st.sampled_from(TOKENS)), min_size=1, max_size=4)


def mutate(data: bytes, muts: list[tuple[str, int, int, bytes]]) -> bytes:
    """Apply the mutations in order; positions are taken modulo the current length."""
    b = bytearray(data)
    for kind, a, c, tok in muts:
        n = len(b)
        if kind == "flip" and n:
            b[a % n] ^= 1 << (c % 8)
        elif kind == "insert":
            b[a % (n + 1):a % (n + 1)] = tok
        elif kind == "overwrite" and n:
            b[a % n:a % n + len(tok)] = tok
        elif kind == "delete" and n:
            del b[a % n:a % n + 1 + c % 8]
        elif kind == "truncate":
            del b[a % (n + 1):]
        elif kind == "dup_line":
            lines = bytes(b).splitlines(keepends=True) or [b""]
            k = a % len(lines)
            b = bytearray(b"".join([*lines[:k + 1], lines[k], *lines[k + 1:]]))
        elif kind == "number":
            nums = list(_NUMBER_RE.finditer(b))
            if nums:
                m = nums[a % len(nums)]
                b[m.start():m.end()] = NUMBERS[c % len(NUMBERS)]
        elif kind == "bom":
            b[0:0] = b"\xef\xbb\xbf"
    return bytes(b)


def check_case(target: Target, tree: Path, data: bytes, argv: list[str]) -> None:
    """Run the command on the tree with ``data`` in the target file and check the contract; the tree is
    restored afterwards (one tree per parser, not a copy per case: creating and removing folders costs more
    than the run on most disks)."""
    path = tree / target.file
    original = path.read_bytes()
    out = tree.parent / "out"
    try:
        path.write_bytes(data)
        before = snapshot(tree)
        res = lsi(*[str(out) if a == OUT else a for a in argv])
        assert res.code in (0, 1, 2), f"exit {res.code}: {res.err}"
        assert "Traceback" not in res.err, res.err
        assert snapshot(tree) == before, "the input changed"
        if res.code != 0:
            assert not out.exists(), "a failed run left OUT behind"
    finally:
        path.write_bytes(original)
        if out.exists():
            shutil.rmtree(out)


@pytest.fixture
def workdir(tmp_path: Path) -> Iterator[Path]:
    """A scratch folder in memory (/dev/shm) where there is one: each case writes OUT and its temporary
    folder, and on some disks removing a folder takes milliseconds."""
    shm = Path("/dev/shm")
    if not (shm.is_dir() and os.access(shm, os.W_OK)):
        yield tmp_path
        return
    d = Path(tempfile.mkdtemp(prefix="lsi-fuzz-", dir=shm))
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


@pytest.fixture
def one_parser(monkeypatch: pytest.MonkeyPatch) -> None:
    """``cli.main`` builds its argparse tree on every call (a third of a case's time); build it once. The
    parser is not changed by parsing, so every case still runs the real ``main``."""
    parser = cli.build_parser()
    monkeypatch.setattr(cli, "build_parser", lambda: parser)


# Readers another helper owns (issue 13): a crash there is marked, not fixed here. Filled from the runs.
_RIG_INT = ("OverflowError in ingest/rig.py _chunk: a rig camera width/height such as 99999999999999999999999 "
            "is not bounded by the rig reader (readers/rig_model.py)")
_TABLE_INT = ("OverflowError in readers/text_table.py _slow_table: a timestamp such as 99999999999999999999999 "
              "overflows int64 nanoseconds")
OTHERS: dict[str, str] = {}  # targets whose reader is known to crash (xfail with the reason); none now


def _params() -> list:
    out = []
    for t in TARGETS:
        marks = [pytest.mark.xfail(strict=False, reason=OTHERS[t.name])] if t.name in OTHERS else []
        out.append(pytest.param(t, id=re.sub(r"[^A-Za-z0-9]+", "-", t.name).strip("-"), marks=marks))
    return out


@pytest.mark.parametrize("target", _params())
@pytest.mark.usefixtures("one_parser")
def test_fuzz_parser(target: Target, workdir: Path, request: pytest.FixtureRequest) -> None:
    tree = workdir / "tree"
    argv = target.build(tree)
    valid = (tree / target.file).read_bytes()
    check_case(target, tree, valid, argv)  # the starting point itself must run cleanly
    n = EXAMPLES * (LONG_FACTOR if request.config.getoption("--fuzz-long") else 1)

    @settings(max_examples=n, deadline=None, derandomize=not request.config.getoption("--fuzz-long"),
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(MUTATIONS)
    def fuzz(muts: list[tuple[str, int, int, bytes]]) -> None:
        check_case(target, tree, mutate(valid, muts), argv)

    fuzz()
