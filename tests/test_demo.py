"""``lsi demo``: the whole chain on a tiny synthetic capture, from nothing."""

from __future__ import annotations

import importlib.util
import json

import pytest

from lsi_tools.cli import main

# Imported lazily by the code under test: skip (not fail) without the [3d] extra or matplotlib (HTML report).
pytest.importorskip("trimesh")
pytest.importorskip("open3d")
pytest.importorskip("PIL")
pytest.importorskip("matplotlib")

TINY = ["--locations", "12", "--image-size", "24x16", "--epochs", "2"]


def test_demo_runs_end_to_end_and_refuses_to_overwrite(tmp_path, capsys):
    d = tmp_path / "demo"
    assert main(["demo", str(d), *TINY, "--no-train"]) == 0
    text = capsys.readouterr().out
    assert "regressor skipped (--no-train)" in text
    for name in ("official", "spatial-2m"):
        html = d / f"report-{name}.html"
        assert html.is_file() and html.read_text().lstrip().lower().startswith("<!doctype html")
        assert str(html.resolve()) in text
        assert (d / "dataset" / "splits" / f"{name}.parquet").is_file()
        report = json.loads((d / f"report-{name}.json").read_text())
        assert report  # the JSON report is the source of truth of the HTML page
    # Both converters agree with the ground truth to rounding (the demo prints the largest error).
    lines = [ln for ln in text.splitlines() if "vs ground truth" in ln]
    assert len(lines) == 2 and all("72 frames" in ln for ln in lines)
    errs = [float(w) for ln in lines for w in ln.replace(",", " ").split() if "e-" in w or w == "0.0e+00"]
    assert len(errs) == 4 and max(errs) < 1e-9
    manifest = json.loads((d / "dataset" / "dataset.json").read_text())
    assert manifest["counts"]["frames"] == 72 and manifest["georef"] is not None

    assert main(["demo", str(d), *TINY]) == 1
    err = capsys.readouterr().err
    assert "already exists" in err and "Traceback" not in err
    assert main(["demo", str(d), *TINY, "--overwrite"]) == 0
    if importlib.util.find_spec("torch") is None:
        assert "regressor skipped: it needs the [torch] extra" in capsys.readouterr().out
    else:  # the regressor ran on the spatial split and its section joined that split's report
        capsys.readouterr()
        assert (d / "models" / "spatial-2m-lstm.pt").is_file()
        sections = json.loads((d / "report-spatial-2m.json").read_text())["sections"]
        ids = [s["id"] for s in sections]
        assert "regressor" in ids, ids
