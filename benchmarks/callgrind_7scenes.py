"""Instruction count of the 7-Scenes conversion, which (unlike seconds) does not depend on the machine's load.

Usage, for a tree ROOT (a checkout, or a `git worktree` of an older commit) and MODE `warm` or `full`:
    PYTHONPATH=ROOT valgrind --tool=callgrind --callgrind-out-file=/tmp/cg.out \
        .venv/bin/python benchmarks/callgrind_7scenes.py ROOT MODE OUT
`warm` converts only the `heads` scene (paying the lazy imports); `full` does that and then the whole
43,000-frame tree from bench_7scenes.py (run that once first to generate it). The conversion's count is
full minus warm; compare two trees by that difference (RESULTS.md, issue 13).
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

TREE = Path(__file__).resolve().parent / "_work" / "7scenes_full"


def main() -> None:
    root, mode, out = sys.argv[1], sys.argv[2], Path(sys.argv[3])
    sys.path.insert(0, root)
    try:
        from lsi_tools.ingest.base import run_conversion
        from lsi_tools.ingest.sevenscenes import SevenScenes
    except ImportError:  # trees from before the stage layout (issue 16)
        from lsi_tools.converters.base import run_conversion  # type: ignore[no-redef]
        from lsi_tools.converters.sevenscenes import SevenScenes  # type: ignore[no-redef]
    shutil.rmtree(out, ignore_errors=True)
    run_conversion(SevenScenes(TREE, scenes=("heads",)), Path(str(out) + "-warm"), images="none", overwrite=True)
    if mode == "full":
        run_conversion(SevenScenes(TREE), out, images="none")


if __name__ == "__main__":
    main()
