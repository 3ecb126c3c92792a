"""`lsi validate --html` draws thumbnails of the images: an image whose header claims more pixels than the
limit is never decoded, and an image the decoder cannot read is a note in the page, never a traceback."""

from __future__ import annotations

import json

import pytest
from hostile_kit import run_cli
from kit import jpeg_bytes, png_bytes

pytest.importorskip("matplotlib")
pytest.importorskip("PIL")


def dataset_with(tmp_path, bad: dict[int, tuple[bytes, tuple[int, int]]]):
    """The injection suite's small image dataset, then image ``k`` replaced by bytes claiming ``size`` for each
    ``k: (bytes, size)`` of ``bad``, its frame given that size and a camera of its own (by hand, as a foreign
    tool might: each header matches the table, so the image checks pass and the thumbnails are drawn)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from test_html_injection import image_dataset

    from lsi_tools.core import io

    root = image_dataset(tmp_path)
    f = pq.read_table(root / io.FRAMES)
    cols = {n: f.column(n).to_pylist() for n in ("image_path", "width", "height", "camera_id")}
    for k, (data, (w, h)) in bad.items():
        (root / "images" / f"{k:03d}.jpg").write_bytes(data)
        row = cols["image_path"].index(f"images/{k:03d}.jpg")
        cols["width"][row], cols["height"][row], cols["camera_id"][row] = w, h, f"bad{k}"
    for name in ("width", "height", "camera_id"):
        i = f.schema.get_field_index(name)
        f = f.set_column(i, f.schema.field(i), pa.array(cols[name], f.schema.field(i).type))
    pq.write_table(f, root / io.FRAMES)
    ids = f.column("image_id").to_pylist()  # the split again, for this frames.parquet
    io.write_split(root, "rnd", ids, ["test" if (i // 2) % 2 else "train" for i in range(len(ids))],
                   {"params": {"mode": "hand"}}, overwrite=True)
    return root


def page_of(res, tmp_path) -> str:
    assert res.code in (0, 1), res.err[-2000:]
    assert "Traceback" not in res.err and "Warning" not in res.err, res.err[-2000:]
    assert len(res.err.strip().splitlines()) <= 1, res.err[-2000:]  # validate's own summary line at most
    return (tmp_path / "r.html").read_text()


def test_a_pixel_bomb_header_is_not_decoded(tmp_path):
    # 10000 x 10000 = 1e8 pixels: under lsi's limit (1.2e8) but over Pillow's own bomb warning (~8.9e7), no data
    root = dataset_with(tmp_path, {3: (png_bytes(100_000, 100_000) + b"\x00" * 64, (100_000, 100_000)),
                                   5: (png_bytes(2**31 - 1, 2**31 - 1), (2**31 - 1, 2**31 - 1)),
                                   6: (png_bytes(10_000, 10_000), (10_000, 10_000))})
    res = run_cli("validate", root, "--split", "rnd", "--html", tmp_path / "r.html", "-q")
    page = page_of(res, tmp_path)
    assert res.peak_mb < 1024, res.peak_mb
    # named in the page: by the pictures' note (or by an image check that refuses it first)
    assert "003.jpg" in page and "100000x100000" in page and "LSI_LIMIT_PIXELS" in page
    assert "005.jpg" in page and "2147483647x2147483647" in page
    if "image(s) not shown" in page:
        assert "3 image(s) not shown" in page and "006.jpg: cannot be decoded" in page
        assert page.count("data:image/jpeg;base64,") >= 4  # the other images are still shown


def test_an_undecodable_image_is_a_note_not_a_crash(tmp_path):
    root = dataset_with(tmp_path, {
        3: (jpeg_bytes(32, 24), (32, 24)),                                                   # no scan at all
        5: (jpeg_bytes(32, 24)[:-2] + b"\xff\xda\x00\x08" + b"\x17" * 40, (32, 24)),         # a broken scan
        6: (png_bytes(32, 24) + b"\x00\x00\x00\x0cIDATnot-zlib!" * 4, (32, 24))})             # not zlib data
    res = run_cli("validate", root, "--split", "rnd", "--html", tmp_path / "r.html", "-q")
    page = page_of(res, tmp_path)
    assert "3 image(s) not shown" in page
    assert all(f"{k:03d}.jpg: cannot be decoded" in page for k in (3, 5, 6))


def test_validate_names_images_over_the_pixel_limit_as_a_warning(tmp_path, monkeypatch):
    """The image checks read every header: one over the pixel limit is a warning naming it (prepare and train
    would refuse to decode it), not silence; a raised limit takes it back."""
    from kit import lsi

    root = dataset_with(tmp_path, {2: (png_bytes(20_000, 10_000), (20_000, 10_000))})
    res = lsi("validate", root, "--json", tmp_path / "r.json")
    doc = json.loads((tmp_path / "r.json").read_text())
    found = [f for f in doc["findings"] if f["code"] == "image-over-pixel-limit"]
    assert len(found) == 1 and found[0]["level"] == "warning", (res.err, doc["findings"])
    assert "002.jpg is 20000x10000" in found[0]["message"] and "120,000,000" in found[0]["message"]
    monkeypatch.setenv("LSI_LIMIT_PIXELS", str(200_000_000))
    assert lsi("validate", root, "--json", tmp_path / "r2.json").code in (0, 1)
    doc = json.loads((tmp_path / "r2.json").read_text())
    assert not [f for f in doc["findings"] if f["code"] == "image-over-pixel-limit"]
