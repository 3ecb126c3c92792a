"""The converter kit: path policy (one spelling, inside the root, links followed only inside), quaternion
checks, image sizes and the manifest skeleton."""

from __future__ import annotations

import os

import numpy as np
import pytest
from kit import write_jpeg, write_png

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.ingest.kit import SourceRoot, base_manifest, image_sizes, sha256_bytes, sha256_file, unit_quaternions


def where(i):
    return "list.txt", i + 10  # line of path i


def test_clean_makes_one_spelling_and_keeps_plain_paths_as_given(tmp_path):
    root = SourceRoot(tmp_path)
    got = root.clean(["a/b.png", "a/./b.png", "a//b.png", "./a/b.png", "a/c/../b.png", "x y/z.png"], where)
    assert got.tolist() == ["a/b.png"] * 5 + ["x y/z.png"]


@pytest.mark.parametrize("bad", ["/etc/passwd", "../x.png", "a/../../x.png", "", "a\x00b", ".", "\\x.png"])
def test_clean_refuses_paths_that_are_not_inside(tmp_path, bad):
    with pytest.raises(SourceLayoutError) as e:
        SourceRoot(tmp_path).clean(["ok.png", bad], where)
    assert e.value.path == "list.txt" and e.value.line == 11 and repr(bad) in str(e.value)


def test_duplicates_after_cleaning_name_both_lines(tmp_path):
    root = SourceRoot(tmp_path)
    rels = root.clean(["a/x.png", "b.png", "a/./x.png"], where)
    with pytest.raises(SourceLayoutError) as e:
        root.refuse_duplicates(rels, where)
    assert e.value.line == 12 and "also at list.txt:10" in str(e.value)


def test_find_lists_folders_and_follows_links_inside(tmp_path):
    src = tmp_path / "src"
    write_png(src / "a" / "x.png", 4, 3)
    write_png(src / "real" / "y.png", 4, 3)
    os.symlink(src / "real", src / "linked")           # a folder link that stays inside
    os.symlink(src / "a" / "x.png", src / "a" / "l.png")  # a file link that stays inside
    (src / "a" / "dir.png").mkdir()                      # a folder is not an image
    root = SourceRoot(src)
    rels = np.array(["a/x.png", "a/l.png", "linked/y.png", "a/missing.png", "nofolder/z.png", "a/dir.png"],
                    dtype=object)
    assert root.find(rels, where).tolist() == [True, True, True, False, False, False]
    assert root.sources(rels[:1], np.array([True]))[0] == str(src.absolute() / "a" / "x.png")


def test_find_refuses_a_folder_link_leaving_the_root(tmp_path):
    write_png(tmp_path / "outside" / "y.png", 4, 3)
    (tmp_path / "src").mkdir()
    os.symlink(tmp_path / "outside", tmp_path / "src" / "imgs")
    with pytest.raises(SourceLayoutError) as e:
        SourceRoot(tmp_path / "src").find(np.array(["ok.png", "imgs/y.png"], dtype=object), where)
    assert e.value.line == 11 and "'imgs/y.png'" in str(e.value) and "outside" in str(e.value)


def test_find_refuses_a_file_link_leaving_the_root(tmp_path):
    write_png(tmp_path / "secret.png", 4, 3)
    (tmp_path / "src").mkdir()
    os.symlink(tmp_path / "secret.png", tmp_path / "src" / "x.png")
    with pytest.raises(SourceLayoutError) as e:
        SourceRoot(tmp_path / "src").find(np.array(["x.png"], dtype=object), where)
    assert e.value.line == 10 and "a link to" in str(e.value)


def test_unit_quaternions_normalise_and_count():
    q = np.array([[1.0, 0, 0, 0], [0, 2.0, 0, 0], [1 + 2e-6, 0, 0, 0]])
    n = unit_quaternions(q, where)
    np.testing.assert_array_equal(n.q, [[1, 0, 0, 0], [0, 1, 0, 0], [1, 0, 0, 0]])
    assert n.beyond(1e-6) == 2 and n.beyond(0.5) == 1 and abs(n.max_error - 1.0) < 1e-15


@pytest.mark.parametrize("row, refuse, text", [
    ([0.0, 0, 0, 0], None, "non-zero, finite"),
    ([np.nan, 0, 0, 0], None, "non-zero, finite"),
    ([1.1, 0, 0, 0], 1e-3, "|norm - 1| <= 0.001"),
])
def test_unit_quaternions_refuse_at_the_line(row, refuse, text):
    q = np.array([[1.0, 0, 0, 0], row])
    with pytest.raises(SourceLayoutError) as e:
        unit_quaternions(q, where, refuse_above=refuse)
    assert e.value.line == 11 and text in str(e.value)


def test_image_sizes_and_checksums(tmp_path):
    a, b = write_png(tmp_path / "a.png", 64, 48), write_jpeg(tmp_path / "b.jpg", 30, 20)
    assert image_sizes([str(a), None, b]) == ([64, None, 30], [48, None, 20])
    assert sha256_file(a) == sha256_bytes(a.read_bytes())
    assert sha256_bytes(b"abc") == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"


def test_base_manifest_has_what_validate_requires(tmp_path):
    from lsi_tools.core.checks import check_manifest

    m = base_manifest("n", "fmt", "v1", tmp_path, {"a": "0"}, licence="CC0", world_frame=("w", "doc"),
                      source_extra={"scenes": ["s"]}, notes=["x"], extra_key=1)
    assert m["source"] == {"format": "fmt", "version": "v1", "root": str(tmp_path.resolve()), "files": {"a": "0"},
                           "scenes": ["s"]}
    assert m["world_frame"] == {"name": "w", "doc": "doc"} and m["extra_key"] == 1 and m["georef"] is None
    # io fills schema_version, pose_convention, images, created and counts
    missing = {f.message.split("'")[1] for f in check_manifest(m)}
    assert missing == {"schema_version", "pose_convention", "images", "created", "counts"}


def test_find_images_and_single_camera_columns(tmp_path):
    from lsi_tools.ingest.kit import find_images, single_camera_columns

    write_png(tmp_path / "seq1" / "a.png", 8, 6)
    imgs = find_images(tmp_path, ["seq1/./a.png", "b.jpg"], where)
    assert imgs.rel.tolist() == ["seq1/a.png", "b.jpg"] and imgs.missing == 1
    assert imgs.widths == [8, None] and imgs.out_paths() == ["images/seq1/a.png", None]
    q = np.array([[-1.0, 0, 0, 0], [0.0, 0, 0, 1]])  # w < 0 becomes canonical
    cols = single_camera_columns("fmt", "sc", imgs, q, np.zeros((2, 3)))
    assert cols["image_id"] == ["sc/seq1/a", "sc/b"] == cols["location_id"]
    assert cols["sequence"] == ["seq1", ""] and cols["camera_id"] == ["cam0", "cam0"]
    assert cols["image_path"] == ["images/sc/seq1/a.png", None]
    np.testing.assert_array_equal(cols["world_from_cam_q"], [[1, 0, 0, 0], [0, 0, 0, 1]])


def test_row_and_first_line_checks():
    from lsi_tools.ingest.kit import expect_first_line, refuse_non_finite

    with pytest.raises(SourceLayoutError) as e:
        refuse_non_finite(np.array([[0.0, 1], [np.inf, 0]]), where, "position")
    assert e.value.line == 11 and "a finite position" in str(e.value)
    expect_first_line("f.txt", b"# v1\r\nrest", "# v1")
    with pytest.raises(SourceLayoutError, match="first line '# v1'"):
        expect_first_line("f.txt", b"\xef\xbb\xbf# v1\n", "# v1")
