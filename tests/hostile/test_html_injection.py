"""Script injection into the report pages, checked in a real browser (Debian's headless Chromium).

A real report JSON (lsi validate --json on a small synthetic capture) gets hostile values in EVERY string and
number field, found by walking the JSON (not listed by hand). Each value alone is either refused by the
report check with one line naming the file and the JSON path of that value, or accepted; all the accepted
ones of one payload go into one page, rendered as `lsi evaluate --report R.json --html R.html` re-renders a
report. The pages of every payload, and a `lsi validate --html` page of a dataset whose names are payloads,
are opened in ONE Chromium run (srcdoc frames of one parent page) and their DOM after the scripts ran is
checked: no element, attribute, script or URL that came from the data, nothing ran.
"""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess

import pytest
from kit import lsi

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (scripts/dev.sh installs "
                                "Debian's chromium package when run as root)")
pytest.importorskip("matplotlib")
pytest.importorskip("PIL")

MARK = "document.title='PW'+'NED';top['PW'+'N']=1"  # what it sets is not in its own text
PAYLOADS = [
    f"<img src=x onerror=\"{MARK}\" id=pwned>",
    f"\"><img src=x onerror={MARK} id=pwned>",
    f"' onmouseover='{MARK}' autofocus onfocus='{MARK}' x='",
    f"</script><script id=pwned>{MARK}</script>",
    f"<!--<script>{MARK}</script>-->",
    f"</title></style><svg id=pwned onload=\"{MARK}\">",
    f"javascript:{MARK}",
    f"red;background:url(javascript:{MARK})",
    f"\u2028\u2029</SCRIPT ><iframe id=pwned srcdoc=\"<script>{MARK}</script>\">",
    f"&lt;img src=x onerror={MARK} id=pwned&gt;",
    f"data:text/html,<script>{MARK}</script>",
    "PHNjcmlwdD4=",            # base64 of '<script>': the right alphabet, the wrong bytes
    "iVBORw0KGgo=\" onerror=\"" + MARK,
    "$$ $\\frac{ {{7*7}}",      # mathtext and template syntax
]
NUMBERS = [True, "1", "1<img src=x onerror=alert(1)>", float("nan"), float("inf"), [1], {"a": 1}, None]
TAGS = {"html", "head", "meta", "title", "style", "body", "h1", "h2", "h3", "p", "table", "caption", "thead",
        "tbody", "tr", "th", "td", "section", "figure", "img", "figcaption", "div", "script", "canvas", "span"}
ATTRS = {"charset", "id", "class", "alt", "src", "type", "width", "height", "style", "data-drawn"}

# Runs in the parent page after every frame loaded: what each frame's DOM holds that the page does not write.
PROBE = """<script>window.addEventListener('load',function(){setTimeout(function(){var out=[];
document.querySelectorAll('iframe').forEach(function(f){var d=f.contentDocument,bad=[];
if(!d){out.push(['no document']);return;}if(/PWNED/.test(d.title))bad.push('title '+d.title);
d.querySelectorAll('*').forEach(function(e){var t=e.tagName.toLowerCase();if(TAGS.indexOf(t)<0)bad.push('tag '+t);
if(e.id==='pwned')bad.push('id pwned');for(var i=0;i<e.attributes.length;i++){var a=e.attributes[i];
if(ATTRS.indexOf(a.name)<0)bad.push('attr '+a.name);
if(a.name==='src'&&!/^data:image\\/(png|jpeg);base64,[A-Za-z0-9+\\/=]+$/.test(a.value))bad.push('src '+a.value);
if(a.name==='style'&&!/^background: rgb\\(\\d+, \\d+, \\d+\\);$/.test(a.value))bad.push('style '+a.value);}
if(t==='script'&&e.type!=='application/json'&&e.textContent.indexOf('view3d-data')<0)bad.push('script');});
out.push(bad.slice(0,5));});
if(window.PWN||/PWNED/.test(document.title))out.push(['parent ran it']);
document.getElementById('result').textContent=JSON.stringify(out);},300);});</script>"""


def leaves(v, path=()):
    """(path, value) of every string and number of a JSON value (of a list of numbers, the first and last)."""
    if isinstance(v, dict):
        for k, x in v.items():
            yield from leaves(x, (*path, k))
    elif isinstance(v, list):
        scalars = all(isinstance(x, int | float) or x is None for x in v)
        for i in (sorted({0, len(v) - 1}) if v else ()) if scalars else range(len(v)):
            yield from leaves(v[i], (*path, i))
    elif isinstance(v, str | int | float) and v is not None:
        yield path, v


def jpath(path) -> str:
    return "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in path).lstrip(".")


def put(doc, path, value):
    """A copy of ``doc`` with ``value`` at ``path`` (copying only the containers on the way)."""
    if not path:
        return value
    out = list(doc) if isinstance(doc, list) else dict(doc)
    out[path[0]] = put(doc[path[0]], path[1:], value)
    return out


def image_dataset(tmp, n: int = 8, image: bytes | None = None, size: tuple[int, int] = (32, 24)):
    """n frames, two cameras per location, each with a small JPEG (or the bytes ``image``), PINHOLE
    intrinsics, and a split 'rnd' (half test): a dataset whose report has every kind of field."""
    import io as _io

    import numpy as np
    from PIL import Image

    from lsi_tools.core.io import ImageTransfer, write_dataset, write_split
    from lsi_tools.core.schema import build_frames

    w, h = size
    src, sources, dests = tmp / "src", [], []
    src.mkdir(parents=True)
    for i in range(n):
        if image is None:
            buf = _io.BytesIO()
            Image.fromarray(np.full((h, w, 3), (40 * i) % 255, np.uint8)).save(buf, format="JPEG")
        p = src / f"{i:03d}.jpg"
        p.write_bytes(image if image is not None else buf.getvalue())
        sources.append(p)
        dests.append(f"images/{i:03d}.jpg")
    t = np.zeros((n, 3))
    t[:, 0], t[:, 1] = np.arange(n) // 2, np.arange(n) % 2 * 0.1
    ids = [f"s1/{i // 2:05d}-cam{i % 2}" for i in range(n)]
    cols = {"image_id": ids, "image_path": dests, "dataset": ["d"] * n, "scene": ["sc"] * n,
            "sequence": ["s1"] * n, "location_id": [x[:8] for x in ids], "camera_id": [f"cam{i % 2}" for i in range(n)],
            "world_from_cam_q": np.tile([1.0, 0, 0, 0], (n, 1)), "world_from_cam_t": t, "width": [w] * n,
            "height": [h] * n, "camera_model": ["PINHOLE"] * n, "params": [[20.0, 20.0, w / 2, h / 2]] * n,
            "is_ceiling": np.zeros(n, bool)}
    root = tmp / "ds"
    from frames_factory import minimal_manifest

    write_dataset(root, build_frames(cols), minimal_manifest(), images=ImageTransfer(sources, dests, "copy"))
    labels = ["test" if (i // 2) % 2 else "train" for i in range(n)]
    write_split(root, "rnd", ids, labels, {"params": {"mode": "hand"}})
    return root


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    """A validation report with every kind of section field: tables, figures, image strips, a 3-D view."""
    tmp = tmp_path_factory.mktemp("inject")
    root = image_dataset(tmp)
    res = lsi("validate", root, "--split", "rnd", "--json", tmp / "r.json", "-q")
    assert res.code == 0, res.err
    doc = json.loads((tmp / "r.json").read_text())
    pictures = next(s for s in doc["sections"] if s["id"] == "pictures")
    assert pictures["images"] and pictures["view3d"]["traces"]
    # The figures' PNGs are most of the bytes: a small real PNG in their place keeps ~1500 checks quick.
    small = figure_entry_png()
    for s in doc["sections"]:
        for f in s["figures"]:
            f["png_base64"] = small
    return tmp, doc


def figure_entry_png() -> str:
    from lsi_tools.validate.report import figure_entry, new_figure

    fig = new_figure(0.4, 0.3)
    fig.add_subplot().plot([0, 1])
    return figure_entry(fig, "")["png_base64"]


def hostile_pages(doc) -> tuple[list[str], int, int]:
    """Which fields take a string and which refuse it (and every wrong type at a number), each value alone in
    the document as the re-render gets it; then one page per string payload with that payload at EVERY field
    that took a string. Returns (pages, refused, accepted)."""
    from lsi_tools.core.errors import LsiError
    from lsi_tools.validate.report import render_html

    def outcome(path, v) -> bool:
        try:
            render_html(put(doc, path, v))
        except LsiError as e:
            msg = str(e)
            assert msg.startswith(f"report: {jpath(path)}: expected "), (msg, jpath(path))
            assert "\n" not in msg and "\u2028" not in msg and len(msg) < 300, msg
            return False
        return True

    fields = list(leaves(doc))
    assert len(fields) > 150, len(fields)
    free = [path for k, (path, value) in enumerate(fields) if outcome(path, f"{PAYLOADS[0]}#{k}")]
    tries = [(path, v) for path, value in fields for v in (NUMBERS if not isinstance(value, str) else NUMBERS[:2])]
    took = sum(outcome(path, v) for path, v in tries)
    pages = []
    for payload in PAYLOADS:
        combined = doc
        for k, path in enumerate(free):  # distinct values: section ids stay unique
            combined = put(combined, path, f"{payload}#{k}")
        pages.append(render_html(combined))
    return pages, len(fields) - len(free) + len(tries) - took, len(free) + took


def browse(pages, tmp_path) -> list[list[str]]:
    """What the probe found in each page, all opened in one headless Chromium run."""
    frames = "".join(f'<iframe srcdoc="{html.escape(p, quote=True)}"></iframe>' for p in pages)
    probe = PROBE.replace("TAGS", json.dumps(sorted(TAGS))).replace("ATTRS", json.dumps(sorted(ATTRS)))
    parent = tmp_path / "all.html"
    parent.write_text(f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>all</title></head><body>"
                      f"<pre id='result'>not run</pre>{frames}{probe}</body></html>", encoding="utf-8")
    r = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                        "--disable-background-networking", "--disable-component-update", "--disable-sync",
                        f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=5000", "--dump-dom",
                        parent.as_uri()], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    got = re.search(r"<pre id=\"result\">(.*?)</pre>", r.stdout, re.S)
    assert got and got.group(1) != "not run", r.stdout[:500]
    return json.loads(html.unescape(got.group(1)))


def hostile_dataset(tmp_path):
    """A dataset whose every name is a payload (written by hand, as a foreign tool might) and its split."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from frames_factory import grid_frames, minimal_manifest

    from lsi_tools.core import io

    f = grid_frames(4, 2)
    n = f.num_rows
    hostile = {"image_id": [f"{PAYLOADS[i % 10]}{i}" for i in range(n)], "scene": [PAYLOADS[3]] * n,
               "sequence": [PAYLOADS[1]] * n, "camera_id": [PAYLOADS[(i % 2) * 5] for i in range(n)],
               "dataset": [PAYLOADS[2]] * n, "location_id": [f"{PAYLOADS[8]}{i // 2}" for i in range(n)],
               "camera_model": [PAYLOADS[9]] * n}
    for name, vals in hostile.items():
        i = f.schema.get_field_index(name)
        f = f.set_column(i, f.schema.field(i), pa.array(vals, f.schema.field(i).type))
    root = io.write_dataset(tmp_path / "evil", grid_frames(4, 2), dict(minimal_manifest(), name=PAYLOADS[0])).root
    pq.write_table(f, root / io.FRAMES)
    ids = f.column("image_id").to_pylist()
    split = PAYLOADS[0].replace("/", "")  # a split name is a file name
    io.write_split(root, split, ids, ["test" if i % 4 < 2 else "train" for i in range(n)], {"params": {"m": "x"}})
    return root, split


def test_no_hostile_report_field_or_dataset_name_runs_script_in_chromium(real, tmp_path):
    _, doc = real
    pages, refused, accepted = hostile_pages(doc)
    assert refused > 100 and accepted > 100, (refused, accepted)
    root, split = hostile_dataset(tmp_path)
    res = lsi("validate", root, "--split", split, "--html", tmp_path / "evil.html", "-q")
    assert res.code in (0, 1) and "Traceback" not in res.err, res.err
    page = (tmp_path / "evil.html").read_text()
    assert "id=pwned" in page  # the payloads reached the page (escaped)
    found = browse([*pages, page], tmp_path)
    assert len(found) == len(pages) + 1
    assert all(f == [] for f in found), found


@pytest.mark.parametrize("at, value, where", [
    (("counts", "error"), "<img src=x onerror=alert(1)>", "counts.error"),
    (("sections", 1, "figures", 0, "png_base64"), "x\" onerror=\"alert(1)", "sections[1].figures[0].png_base64"),
    (("sections", "pictures", "images", 0, "items", 0, "jpeg_base64"), "PHNjcmlwdD4=", ".images[0].items[0].jpeg_"),
    (("sections", "pictures", "view3d", "traces", 0, "color"), "red;background:url(javascript:x)", ".traces[0].color"),
    (("sections", "pictures", "view3d", "traces", 0, "x", 0), float("nan"), ".view3d.traces[0].x[0]"),
])
def test_evaluate_refuses_a_crafted_report_in_one_line_before_any_work(real, tmp_path, at, value, where):
    tmp, doc = real
    if at[1] == "pictures":
        at = ("sections", next(i for i, s in enumerate(doc["sections"]) if s["id"] == "pictures"), *at[2:])
    bad = tmp_path / "R.json"
    bad.write_text(json.dumps(put(doc, at, value)))  # NaN as the JSON token NaN, which json.loads reads
    before = bad.read_bytes()
    res = lsi("evaluate", tmp / "ds", "--split", "rnd", "--model", tmp_path / "none.pt", "--report", bad,
              "--html", tmp_path / "R.html", "--json", tmp_path / "e.json")
    assert res.code == 1 and len(res.err.strip().splitlines()) == 1 and "Traceback" not in res.err, res.err
    assert f"{bad}: sections" in res.err or f"{bad}: counts" in res.err, res.err
    assert where in res.err, res.err
    assert bad.read_bytes() == before and not (tmp_path / "R.html").exists()
