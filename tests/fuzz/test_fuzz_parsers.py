"""Byte-mutation fuzzing of every parser through the real command line (issue 13).

Each case starts from a VALID input tree (``targets.py``), applies one to four byte mutations to one file
(flip a bit, insert or overwrite with a telling byte string, delete, truncate, duplicate a line, replace a
number with nan/1e999/-0/huge, put a BOM in front) and runs ``lsi_tools.cli.main`` on it. The contract:
exit 0 or 1 (2 for usage), never an exception escaping ``main``, no traceback printed, the input tree
byte-identical after the run, and no OUT left behind by a failed conversion.

A few hundred cases per parser by default; ``pytest --fuzz-long`` multiplies them (thousands per parser).
Failing cases are kept by hypothesis in ``.hypothesis/`` and replayed first on the next run; every crash
found gets a plain regression row in ``tests/bad_inputs/``.
"""

from __future__ import annotations

import re
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from kit import lsi, snapshot
from targets import OUT, TARGETS, Target

EXAMPLES = 40  # per parser in the default run; --fuzz-long multiplies this by LONG_FACTOR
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


def check_case(target: Target, template: Path, data: bytes, argv: list[str]) -> None:
    """Run the command on a copy of the tree holding ``data`` and check the contract."""
    work = Path(tempfile.mkdtemp(prefix="fuzz-", dir=template.parent))
    try:
        tree = work / "tree"
        shutil.copytree(template, tree, symlinks=True)
        (tree / target.file).write_bytes(data)
        before = snapshot(tree)
        out = work / "out"
        args = [str(out) if a == OUT else a.replace(str(template), str(tree)) for a in argv]
        res = lsi(*args)
        assert res.code in (0, 1, 2), f"exit {res.code}: {res.err}"
        assert "Traceback" not in res.err, res.err
        assert snapshot(tree) == before, "the input changed"
        if res.code != 0:
            assert not out.exists(), "a failed run left OUT behind"
    finally:
        shutil.rmtree(work, ignore_errors=True)


# Readers another helper owns (issue 13): a crash there is marked, not fixed here. Filled from the runs.
OTHERS: dict[str, str] = {}


def _params() -> list:
    out = []
    for t in TARGETS:
        marks = [pytest.mark.xfail(strict=False, reason=OTHERS[t.name])] if t.name in OTHERS else []
        out.append(pytest.param(t, id=re.sub(r"[^A-Za-z0-9]+", "-", t.name).strip("-"), marks=marks))
    return out


@pytest.mark.parametrize("target", _params())
def test_fuzz_parser(target: Target, tmp_path: Path, request: pytest.FixtureRequest) -> None:
    template = tmp_path / "template"
    argv = target.build(template)
    valid = (template / target.file).read_bytes()
    check_case(target, template, valid, argv)  # the starting point itself must convert
    n = EXAMPLES * (LONG_FACTOR if request.config.getoption("--fuzz-long") else 1)

    @settings(max_examples=n, deadline=None, derandomize=not request.config.getoption("--fuzz-long"),
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(MUTATIONS)
    def fuzz(muts: list[tuple[str, int, int, bytes]]) -> None:
        check_case(target, template, mutate(valid, muts), argv)

    fuzz()
