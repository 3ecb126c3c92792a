"""--overwrite replaces only what lsi wrote, and no output option can plant lsi's marker or write into a folder
lsi owns (issue 21, class 1). Each case: the user's files are byte-identical afterwards."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from frames_factory import grid_frames, minimal_manifest
from kit import lsi, snapshot, write_png

from lsi_tools.core import io
from lsi_tools.core.inventory import MARKER, read_inventory


def _csv(root: Path, n: int = 12) -> Path:
    """A pose CSV with ``n`` images on a line, and the images themselves (so exports can link them)."""
    rows = []
    for i in range(n):
        write_png(root / "img" / f"{i:03d}.png", 8, 6)
        rows.append(f"img/{i:03d}.png, 1, 0, 0, 0, {i * 3.0!r}, 0, 0")
    f = root / "poses.csv"
    f.write_text("image, qw, qx, qy, qz, cx, cy, cz\n" + "".join(r + "\n" for r in rows))
    return f


def _convert(src: Path, out: Path, *more: str):
    return lsi("convert", "csv", src, out, "--rotation", "world_from_cam", "-q", *more)


def _user_folder(root: Path, marker_file: str) -> Path:
    u = root / "u"
    u.mkdir()
    (u / marker_file).write_text("{}")
    (u / "thesis.tex").write_text("years of work")
    return u


@pytest.mark.parametrize("marker_file", ["dataset.json", "ground_truth.parquet", MARKER])
@pytest.mark.parametrize("verb", ["convert", "export", "synth"])
def test_a_users_folder_is_never_replaced(tmp_path, marker_file, verb):
    """Whatever lsi-looking file a user's folder holds (an old marker name, even a hand-made .lsi-output), it is
    not an lsi folder: every writer's --overwrite refuses it, exit 1, nothing deleted."""
    src = _csv(tmp_path / "src")
    u = _user_folder(tmp_path, marker_file)
    before = snapshot(u)
    if verb == "convert":
        res = _convert(src, u, "--overwrite")
    elif verb == "export":
        assert _convert(src, tmp_path / "ds").code == 0
        res = lsi("export", tmp_path / "ds", "--format", "tum", u, "--overwrite", "-q")
    else:
        res = lsi("synth", u, "--locations", "1", "--image-size", "16x12", "--overwrite", "-q")
    assert res.code == 1, res.err
    assert "was not written by lsi" in res.err and "Traceback" not in res.err
    assert snapshot(u) == before


@pytest.mark.parametrize("where", ["thesis.tex", "splits/thesis.tex", "images/notes.txt", "sub/deep/x.bin"])
def test_a_file_added_to_an_lsi_folder_stops_the_overwrite_by_name(tmp_path, where):
    src = _csv(tmp_path / "src")
    out = tmp_path / "ds"
    assert _convert(src, out, "--images", "copy").code == 0
    assert lsi("split", out, "--name", "r", "--mode", "random", "--test-fraction", "0.3", "-q").code == 0
    (out / where).parent.mkdir(parents=True, exist_ok=True)
    (out / where).write_text("mine")
    before = snapshot(out)
    res = _convert(src, out, "--overwrite")
    named = "ds/sub:" if where.startswith("sub/") else where  # a folder lsi never made is named itself
    assert res.code == 1 and named in res.err and "nothing deleted" in res.err, res.err
    assert snapshot(out) == before
    (out / where).unlink()  # once the user's things are gone, lsi replaces its own folder as before
    if where.startswith("sub/"):
        shutil.rmtree(out / "sub")
    assert _convert(src, out, "--overwrite").code == 0
    assert not (out / "splits").exists()


def test_an_lsi_link_replaced_by_a_real_file_is_kept(tmp_path):
    """An image lsi linked, turned by the user into a real file: the same name, another kind: not lsi's now."""
    src = _csv(tmp_path / "src")
    out = tmp_path / "ds"
    assert _convert(src, out, "--images", "link").code == 0
    link = next(p for p in (out / "images").rglob("*") if p.is_symlink())
    link.unlink()
    link.write_bytes(b"my edited image")
    res = _convert(src, out, "--overwrite")
    assert res.code == 1 and "was changed since lsi wrote it" in res.err, res.err
    assert link.read_bytes() == b"my edited image"


def test_what_lsi_adds_to_its_own_dataset_is_in_the_inventory(tmp_path):
    """A split, reports written into the dataset (one in a folder the user made for them): lsi's, so a later
    --overwrite may replace them; a file the user then adds beside them is not."""
    src = _csv(tmp_path / "src")
    out = tmp_path / "ds"
    assert _convert(src, out).code == 0
    assert lsi("split", out, "--name", "r", "--mode", "random", "--test-fraction", "0.3", "-q").code == 0
    (out / "reports").mkdir()
    for target in (out / "r.json", out / "reports" / "r.json"):
        assert lsi("validate", out, "--json", target, "-q").code in (0, 1)
        assert target.is_file()
    inv = read_inventory(out)
    assert inv is not None and inv.get("splits/r.parquet") == "f" and inv.get("splits") == "d"
    assert inv.get("r.json") == "f" and inv.get("reports/r.json") == "f"
    (out / "reports" / "notes.md").write_text("mine")
    res = _convert(src, out, "--overwrite")
    assert res.code == 1 and "reports/notes.md" in res.err, res.err
    (out / "reports" / "notes.md").unlink()
    assert _convert(src, out, "--overwrite").code == 0
    assert not (out / "reports").exists() and not (out / "splits").exists()


@pytest.mark.parametrize("content", [
    "written by lsi_tools; --overwrite may replace this folder\n",  # the marker of an lsi without an inventory
    "",
    "lsi_tools output inventory 2: junk\nf \"thesis.tex\"\n",
])
def test_a_marker_without_a_valid_inventory_protects_the_folder(tmp_path, content):
    src = _csv(tmp_path / "src")
    out = tmp_path / "ds"
    assert _convert(src, out).code == 0
    (out / MARKER).write_text(content)
    (out / "thesis.tex").write_text("mine")
    before = snapshot(out)
    assert _convert(src, out, "--overwrite").code == 1
    assert snapshot(out) == before


def test_an_empty_folder_may_be_written_over(tmp_path):
    src = _csv(tmp_path / "src")
    (tmp_path / "empty").mkdir()
    assert _convert(src, tmp_path / "empty", "--overwrite").code == 0


def _dataset(tmp_path: Path) -> Path:
    return io.write_dataset(tmp_path / "ds", grid_frames(6, 2), minimal_manifest()).root


@pytest.mark.parametrize("argv", [
    ["validate", "{ds}", "--json", "{u}/.lsi-output"],
    ["validate", "{ds}", "--html", "{u}/.lsi-output"],
    ["validate", "{ds}", "--json", "{ds}/.lsi-output", "--overwrite"],
    ["validate", "{ds}", "--json", "{u}/.x.lock"],
    ["validate", "{ds}", "--json", "{u}/.r.json.tmp-1-0123abcd"],
    ["validate", "{ds}", "--json", "{u}/link"],  # a link whose target is a marker
    ["export", "{ds}", "--format", "tum", "{u}/.lsi-output"],
])
def test_no_output_option_may_name_the_marker(tmp_path, argv):
    ds = _dataset(tmp_path)
    u = tmp_path / "u"
    u.mkdir()
    (u / "thesis.tex").write_text("mine")
    (u / "link").symlink_to(ds / MARKER)
    before, ds_before = snapshot(u), snapshot(ds)
    res = lsi(*[a.format(ds=ds, u=u) for a in argv], "-q")
    assert res.code == 2 and "bookkeeping" in res.err, res.err
    assert snapshot(u) == before and snapshot(ds) == ds_before
    assert not (u / MARKER).exists()


def test_no_output_may_lie_inside_a_folder_lsi_wrote_for_something_else(tmp_path):
    """An export, a capture, another dataset: writing into them would put a file lsi did not list there (or, with
    an inventory updated, make a user's later file look like lsi's)."""
    ds = _dataset(tmp_path)
    other = io.write_dataset(tmp_path / "other", grid_frames(2, 1), minimal_manifest()).root
    assert lsi("export", ds, "--format", "tum", tmp_path / "exp", "-q").code == 0
    before = snapshot(other), snapshot(tmp_path / "exp")
    for argv in (["validate", ds, "--json", other / "r.json"],
                 ["validate", ds, "--html", tmp_path / "exp" / "sub" / "r.html"],
                 ["export", ds, "--format", "tum", other / "exports" / "tum"],
                 ["convert", "csv", _csv(tmp_path / "src"), tmp_path / "exp" / "ds2", "--rotation",
                  "world_from_cam"]):
        res = lsi(*argv, "-q")
        assert res.code == 1 and "a folder lsi wrote" in res.err, (argv, res.err)
    assert (snapshot(other), snapshot(tmp_path / "exp")) == before


def test_inventory_lists_every_entry_of_an_export(tmp_path):
    ds = _dataset(tmp_path)
    assert lsi("export", ds, "--format", "tum", tmp_path / "exp", "-q").code == 0
    inv = read_inventory(tmp_path / "exp")
    found = {str(p.relative_to(tmp_path / "exp")) for p in (tmp_path / "exp").rglob("*") if p.name != MARKER}
    assert inv is not None and set(inv) == found and found
    # hand-computed: the marker's own lines hold every name once, as JSON strings after a kind letter
    lines = (tmp_path / "exp" / MARKER).read_text().splitlines()[1:]
    assert sorted(json.loads(line[2:]) for line in lines) == sorted(found)
    assert np.all([line[0] in "fld" and line[1] == " " for line in lines])


def test_an_export_inside_its_own_dataset_is_listed_and_replaced_with_it(tmp_path):
    """Writing into the dataset the command reads is lsi writing into its own folder: listed, so a later
    --overwrite of the dataset replaces the export too (and a user's file beside it stops it)."""
    src = _csv(tmp_path / "src")
    out = tmp_path / "ds"
    assert _convert(src, out).code == 0
    assert lsi("export", out, "--format", "tum", out / "exports" / "tum", "-q").code == 0
    inv = read_inventory(out)
    assert inv is not None and inv.get(f"exports/tum/{MARKER}") == "f" and inv.get("exports") == "d"
    (out / "exports" / "mine.txt").write_text("mine")
    assert _convert(src, out, "--overwrite").code == 1
    (out / "exports" / "mine.txt").unlink()
    assert _convert(src, out, "--overwrite").code == 0 and not (out / "exports").exists()
