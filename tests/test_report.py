"""The JSON report and its self-contained HTML page: plots embedded, every number from the JSON, add_section."""

from __future__ import annotations

import base64
import html
import json
import re

import numpy as np
import pyarrow as pa
import pytest
from frames_factory import grid_frames, minimal_manifest

from lsi_tools.cli import main
from lsi_tools.core import io
from lsi_tools.core.errors import LsiError
from lsi_tools.validate import report

pytest.importorskip("matplotlib")


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """10 locations 1 m apart, 2 cameras; every third location is test (interleaved on purpose)."""
    tmp = tmp_path_factory.mktemp("rep")
    f = grid_frames(10, 2)
    root = io.write_dataset(tmp / "ds", f, minimal_manifest()).root
    ids = f.column("image_id").to_pylist()
    labels = ["test" if (i // 2) % 3 == 1 else "train" for i in range(len(ids))]
    io.write_split(root, "s", ids, labels, {"params": {"mode": "hand"}})
    j, h = tmp / "r.json", tmp / "r.html"
    assert main(["validate", str(root), "--split", "s", "--json", str(j), "--html", str(h)]) == 0
    return root, j, h


def cells(doc):
    for s in doc["sections"]:
        for t in s["tables"]:
            for r in t["rows"]:
                yield from r


def test_html_embeds_every_figure_of_the_json(written):
    _, j, h = written
    doc, page = json.loads(j.read_text()), h.read_text()
    figs = [f for s in doc["sections"] for f in s["figures"]]
    # map, images per camera, images per sequence, nearest-train histogram
    assert len(figs) == 4
    uris = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert uris == [f["png_base64"] for f in figs]
    assert all(base64.b64decode(u)[:8] == b"\x89PNG\r\n\x1a\n" for u in uris)


def test_html_shows_the_numbers_of_the_json(written):
    _, j, h = written
    doc, page = json.loads(j.read_text()), h.read_text()
    numbers = [c for c in cells(doc) if isinstance(c, int | float) and not isinstance(c, bool)]
    assert len(numbers) > 20
    for v in numbers:
        assert f'<td class="n">{json.dumps(v)}</td>' in page, v
    for c in cells(doc):
        if isinstance(c, str):
            assert f"<td>{html.escape(c)}</td>" in page
    assert html.escape(doc["verdict"]["line"]) in page
    assert all(html.escape(f["message"]) in page for f in doc["findings"])


def test_report_numbers_match_hand_values(written):
    _, j, _ = written
    doc = json.loads(j.read_text())
    lk = next(s for s in doc["sections"] if s["id"] == "leakage")
    # Test locations 1, 4, 7 each sit 1 m from a training location: oracle 1 m / 0 deg, verdict medium
    # (training spacing: locations 0 2 3 5 6 8 9 -> nearest-neighbour distances 2 1 1 1 1 1 1, median 1).
    assert lk["data"]["oracle"]["median_position_m"] == 1.0 and lk["data"]["oracle"]["n"] == 6
    assert lk["data"]["train_spacing_m"] == 1.0 and doc["verdict"]["level"] == "medium"
    hist = lk["figures"][0]["data"]
    assert sum(hist["counts"]) == 6
    split = next(s for s in doc["sections"] if s["id"] == "split")
    per_cam = split["tables"][0]
    assert per_cam["columns"] == ["camera", "train", "test", "all"]
    assert per_cam["rows"] == [["cam0", 7, 3, 10], ["cam1", 7, 3, 10]]


def test_html_needs_nothing_online(written):
    page = written[2].read_text()
    assert not re.search(r"""(src|href)\s*=\s*["'](?!data:)""", page)
    # inline scripts only (the 3-D view's viewer, issue 14): nothing fetched
    assert not re.search(r"<script[^>]*\bsrc\s*=", page) and "<link" not in page and "@import" not in page
    assert "fetch(" not in page and "XMLHttpRequest" not in page


def test_add_section_updates_json_and_html(written, tmp_path):
    _, j, h = written
    jj, hh = tmp_path / "r.json", tmp_path / "r.html"
    jj.write_text(j.read_text())
    sec = {"id": "regressor", "title": "Regressor results", "text": ["trained on s"],
           "tables": [{"columns": ["metric", "value"], "rows": [["median position (m)", 0.4321]]}]}
    doc = report.add_section(jj, sec, html_path=hh)
    assert doc["sections"][-1]["id"] == "regressor"
    assert json.loads(jj.read_text()) == doc
    page = hh.read_text()
    assert "Regressor results" in page and '<td class="n">0.4321</td>' in page
    assert page.count("data:image/png;base64,") == 4  # the old figures survive the re-render
    # The same id replaces the section instead of adding a second one.
    sec["tables"][0]["rows"][0][1] = 0.5
    doc = report.add_section(jj, sec, html_path=hh)
    assert [s["id"] for s in doc["sections"]].count("regressor") == 1
    assert '<td class="n">0.5</td>' in hh.read_text()


@pytest.mark.parametrize("bad, what", [
    ({"title": "no id"}, "report section: id: expected a string, found no value"),
    ({"id": "x", "title": "t", "tables": [{"columns": ["a", "b"], "rows": [[1]]}]},
     "tables[0].rows[0]: expected a list of 2 cells"),
    ({"id": "x", "title": "t", "figures": [{"title": "f"}]}, "figures[0].png_base64: expected base64 PNG data"),
    ({"id": "x", "title": "t", "figures": [{"title": "f", "png_base64": "PHNjcmlwdD4="}]}, "base64 PNG data"),
    ({"id": "x", "title": "t", "text": ["ok", 3]}, "text[1]: expected a string, found 3"),
])
def test_add_section_rejects_bad_sections(written, tmp_path, bad, what):
    jj = tmp_path / "r.json"
    jj.write_text(written[1].read_text())
    before = jj.read_text()
    with pytest.raises(LsiError, match=re.escape(what)):
        report.add_section(jj, bad)
    assert jj.read_text() == before


def test_add_section_needs_a_report(tmp_path):
    with pytest.raises(LsiError, match="no report here"):
        report.add_section(tmp_path / "none.json", {"id": "x", "title": "t"})
    (tmp_path / "bad.json").write_text("{\n  oops")
    with pytest.raises(LsiError, match="bad.json:2"):
        report.add_section(tmp_path / "bad.json", {"id": "x", "title": "t"})


def test_report_files_are_not_overwritten(written, capsys):
    root, j, _ = written
    assert main(["validate", str(root), "--json", str(j)]) == 1
    assert "already exists (pass --overwrite" in capsys.readouterr().err


def test_report_into_missing_folder_is_one_line(written, tmp_path, capsys):
    assert main(["validate", str(written[0]), "--html", str(tmp_path / "no" / "r.html")]) == 1
    e = capsys.readouterr().err
    assert e.count("\n") == 1 and "does not exist" in e


def test_no_split_report_has_overview_map(tmp_path):
    root = io.write_dataset(tmp_path / "ds", grid_frames(3, 2), minimal_manifest()).root
    h = tmp_path / "r.html"
    assert main(["validate", str(root), "--html", str(h)]) == 0
    page = h.read_text()
    assert page.count("data:image/png;base64,") == 1 and "poses-only dataset" in page
    assert '<td class="n">6</td>' in page  # frames


def test_big_map_is_downsampled_but_counted_in_full(monkeypatch):
    monkeypatch.setattr(report, "MAX_MAP_POINTS", 300)
    n = 5000
    rng = np.random.default_rng(1)
    labels = np.where(rng.random(n) < 0.2, "test", "train")
    plot = {"kind": "map", "xy": rng.random((n, 2)) * 100, "dir": np.tile([1.0, 0.0], (n, 1)), "labels": labels}
    fig = report.draw(plot, {})
    shown = fig["data"]["shown_of_total"]
    n_train, n_test = int(np.sum(labels == "train")), int(np.sum(labels == "test"))
    # One rate, 300 / 5000, for both labels (at least 30 each).
    assert shown["train"] == [round(n_train * 300 / n), n_train]
    assert shown["test"] == [round(n_test * 300 / n), n_test]
    assert f"of {n} images" in fig["title"]
    small = dict(plot, labels=np.where(np.arange(n) < 100, "test", "train"))
    assert report.draw(small, {})["data"]["shown_of_total"]["test"] == [30, 100]  # 100 * 0.06 = 6 < 30


def test_figure_helpers_for_later_sections(written, tmp_path):
    fig = report.new_figure(3, 2)
    fig.add_subplot().plot([0, 1], [1, 0])
    entry = report.figure_entry(fig, "loss", {"epochs": [0, 1]})
    assert base64.b64decode(entry["png_base64"])[:4] == b"\x89PNG" and entry["data"] == {"epochs": [0, 1]}
    jj, hh = tmp_path / "r.json", tmp_path / "r.html"
    jj.write_text(written[1].read_text())
    report.add_section(jj, {"id": "train", "title": "Training", "figures": [entry]}, html_path=hh)
    assert entry["png_base64"] in hh.read_text()


def test_a_geo_referenced_map_gets_a_lat_lon_graticule(tmp_path):
    pytest.importorskip("matplotlib")
    from lsi_tools.validate import validate_dataset

    f = grid_frames(6, 1)
    t = np.array([[x, (x % 3) * 2.0, 1.5] for x in range(6)], dtype=float)
    i = f.schema.get_field_index("world_from_cam_t")
    f = f.set_column(i, f.schema.field(i), pa.FixedSizeListArray.from_arrays(pa.array(t.ravel()), 3))
    plain = io.write_dataset(tmp_path / "plain", f, minimal_manifest())
    lat, lon = 48.1 + t[:, 1] * 9e-6, 11.5 + t[:, 0] * 1.3e-5  # a local affine map of x, y
    for name, v in (("lat", lat), ("lon", lon)):
        j = f.schema.get_field_index(name)
        f = f.set_column(j, f.schema.field(j), pa.array(v))
    geo = io.write_dataset(tmp_path / "geo", f, minimal_manifest())
    for ds, expect in ((plain, False), (geo, True)):
        doc = report.build_document(validate_dataset(ds.root))
        fig = next(s for s in doc["sections"] if s["id"] == "overview")["figures"][0]
        assert fig["data"]["latlon_graticule"] is expect


def test_figures_take_any_category_name_quietly(tmp_path):
    """Names are data: '$$' would be mathtext (a ParseException), a 150-character name squeezed the bar chart to
    nothing (matplotlib's 'constrained_layout not applied' UserWarning on stderr). Both draw, with no warning."""
    import warnings

    import pyarrow.parquet as pq
    from frames_factory import grid_frames

    from lsi_tools.validate import validate_dataset

    f = grid_frames(4, 2, seq="S" * 150)
    i = f.schema.get_field_index("camera_id")
    f = f.set_column(i, f.schema.field(i), pa.array(["$$", "$^{$"] * 4, pa.string()))
    root = io.write_dataset(tmp_path / "ds", grid_frames(1, 1), minimal_manifest()).root
    pq.write_table(f, root / io.FRAMES)  # by hand, as a foreign tool might write it
    io.write_split(root, "s", f.column("image_id").to_pylist(), ["train", "train", "test", "test"] * 2,
                   {"params": {"m": "h"}})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        doc = report.build_document(validate_dataset(root, "s"))
        page = report.render_html(doc)
    assert "$^{$" in page and "S" * 150 in page  # the tables keep the whole names
    assert len([f for s in doc["sections"] for f in s["figures"]]) == 4


def test_json_in_a_script_block_cannot_end_the_block():
    from lsi_tools.validate.html_safe import data_uri, is_colour, json_script

    s = json_script({"name": "</script><!--<script>\u2028\u2029&"})
    assert "<" not in s and ">" not in s and "&" not in s and s.isascii()
    assert json.loads(s) == {"name": "</script><!--<script>\u2028\u2029&"}
    assert not any(is_colour(c) for c in ("red", "#12345", "#fff;x:y", "#ffff", "url(x)", " #fff"))
    with pytest.raises(ValueError):
        data_uri(base64.b64encode(b"<svg onload=alert(1)>").decode(), "png")
