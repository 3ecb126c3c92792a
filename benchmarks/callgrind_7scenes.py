"""Instruction count of the 7-Scenes conversion, which (unlike seconds) does not depend on the machine's load.

Usage, for a tree ROOT (a checkout, or a `git worktree` of an older commit) and MODE `warm` or `full`:
    PYTHONPATH=ROOT valgrind --tool=callgrind --callgrind-out-file=/tmp/cg.out \
        .venv/bin/python benchmarks/callgrind_7scenes.py ROOT MODE OUT
`warm` converts only the `heads` scene (paying the lazy imports); `full` does that and then the whole
43,000-frame tree from bench_7scenes.py (run that once first to generate it). The conversion's count is
full minus warm; compare two trees by that difference (RESULTS.md, issue 13).

Small mode (``LSI_BENCH_SMALL=1``, what tests/test_benchmarks.py runs, without valgrind: a count under
callgrind takes minutes): the small tree of ``bench_7scenes.py`` (generated here when absent), ROOT and MODE
default to this checkout and ``full``, and a ratio line of frames converted full / warm.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from pathlib import Path

SMALL = os.environ.get("LSI_BENCH_SMALL") == "1" or "--small" in sys.argv
TREE = Path(__file__).resolve().parent / "_work" / ("7scenes_small" if SMALL else "7scenes_full")


def main() -> None:
    args = [a for a in sys.argv[1:] if a != "--small"]
    if SMALL and not args:
        args = [str(Path(__file__).resolve().parents[1]), "full", tempfile.mkdtemp(prefix="cg-7scenes-") + "/out"]
    root, mode, out = args[0], args[1], Path(args[2])
    sys.path.insert(0, root)
    if SMALL:
        os.environ["LSI_BENCH_SMALL"] = "1"
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        __import__("bench_7scenes").generate()
    try:
        from lsi_tools.ingest.base import run_conversion
        from lsi_tools.ingest.sevenscenes import SevenScenes
    except ImportError:  # trees from before the stage layout (issue 16)
        from lsi_tools.converters.base import run_conversion  # type: ignore[no-redef]
        from lsi_tools.converters.sevenscenes import SevenScenes  # type: ignore[no-redef]
    shutil.rmtree(out, ignore_errors=True)
    warm = run_conversion(SevenScenes(TREE, scenes=("heads",)), Path(str(out) + "-warm"), images="none",
                          overwrite=True)
    if mode == "full":
        full = run_conversion(SevenScenes(TREE), out, images="none")
        if SMALL:
            print(f"ratio frames full / warm: {full.frames.num_rows / warm.frames.num_rows:.2f}x")
            shutil.rmtree(out.parent, ignore_errors=True)


if __name__ == "__main__":
    main()
