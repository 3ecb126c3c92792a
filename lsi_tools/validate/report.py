"""A validation Report -> a JSON document (the source of truth) and one self-contained HTML page.

The HTML embeds its figures as PNG data URIs and loads nothing else, so it opens offline and can be mailed.
It is rendered from the JSON alone, which is why later stages (regressor results, exports) can add a
section to an existing report with ``add_section`` and get both files updated; ``new_figure`` and
``figure_entry`` make a section's pictures the same way the validation report makes its own.

Document (JSON)::

    {"lsi_report": 1, "root": str, "split": str | null, "ok": bool,
     "counts": {"error": int, "warning": int, "info": int},
     "verdict": {"level": "high" | "medium" | "low" | "unknown", "line": str, ...} | null,
     "findings": [{"level", "code", "message", "rows"}],
     "sections": [section, ...]}

Section (rendered generically, in list order; ``id`` is unique within a document)::

    {"id": str, "title": str,
     "text": [str, ...],                                   # paragraphs
     "tables": [{"title": str (optional), "columns": [str, ...], "rows": [[cell, ...], ...]}],
     "figures": [{"title": str, "png_base64": str, "data": {...} (optional: the plotted numbers)}],
     "data": {...}}                                        # optional, machine-readable, not rendered

A cell is a string, a number or null. The page shows a number exactly as the JSON writes it (null as
'-'), so every number in the page can be found in the JSON.
"""

from __future__ import annotations

import base64
import io as _io
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import LsiError, MissingExtraError, OutputExistsError
from lsi_tools.core.limits import check_file_size, load_json
from lsi_tools.validate import report_check
from lsi_tools.validate.html_safe import data_uri, number, text
from lsi_tools.validate.pictures import (
    COLOURS,
    PICTURE_CSS,
    add_pictures,
    draw_graticule,
    page_scripts,
    render_pictures,
)

MAX_MAP_POINTS = 20_000  # positions drawn on the map (sampled per label); the numbers use every image
MAX_ARROWS = 1_500       # viewing directions drawn
MAX_BARS = 40            # categories in a bar chart (the largest ones; the table keeps all)
LABEL_CHARS = 40         # characters of a category name on a figure (the tables keep the whole name)


# --------------------------------------------------------------------------- document
def build_document(report: Any, figures: bool = True) -> dict[str, Any]:
    """The JSON document of a ``lsi_tools.validate.Report``, with its figures drawn when ``figures``."""
    doc = report.to_json()
    if figures:
        by_id = {s["id"]: s for s in doc["sections"]}
        for plot in report.plots:
            sec = by_id.get(plot["section"])
            if sec is not None and plot["kind"] == "pictures":
                add_pictures(sec, plot)
            elif sec is not None:
                sec["figures"].append(draw(plot, sec))
    return doc


def check_section(section: Any) -> None:
    """LsiError naming the field if ``section`` does not follow the section format above."""
    report_check.check_section(section)


def read_report(path: str | Path) -> dict[str, Any]:
    """The checked JSON document of a report written by 'lsi validate --json': read within the JSON size and
    depth limits and checked against the format above (LsiError naming the file and the JSON path)."""
    path = Path(path)
    try:
        check_file_size(path, "json_bytes", "a JSON report")
        raw = path.read_bytes()
    except FileNotFoundError:
        raise LsiError(f"{path}: no report here (write one with 'lsi validate --json')") from None
    except OSError as e:
        raise LsiError(f"{path}: cannot read the report ({e.strerror or e})") from None
    try:  # UTF-8 only, as lsi writes it (json.loads on bytes would guess UTF-16 from a stray 0xff 0xfe)
        body = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise LsiError(f"{path}: expected a JSON report (UTF-8), found the byte 0x{raw[e.start]:02x} at "
                       f"offset {e.start}") from None
    doc = load_json(body, path, "a JSON report")
    report_check.check_document(doc, str(path))
    return doc


def add_section(json_path: str | Path, section: dict[str, Any], html_path: str | Path | None = None
                ) -> dict[str, Any]:
    """Add ``section`` to the report at ``json_path`` (replacing one with the same id), rewrite the JSON
    and, if ``html_path`` is given, re-render the HTML page from it. Returns the updated document."""
    check_section(section)
    path = Path(json_path)
    doc = read_report(path)
    full = {"text": [], "tables": [], "figures": [], **section}
    ids = [s.get("id") for s in doc["sections"]]
    if full["id"] in ids:
        doc["sections"][ids.index(full["id"])] = full
    else:
        doc["sections"].append(full)
    write_report(doc, json_path=path, html_path=html_path, overwrite=True)
    return doc


def write_report(doc: dict[str, Any], json_path: str | Path | None = None, html_path: str | Path | None = None,
                 overwrite: bool = False) -> None:
    """Write the document as JSON and/or HTML, each atomically; existing files only with ``overwrite``."""
    targets = [(Path(p), kind) for p, kind in ((json_path, "json"), (html_path, "html")) if p is not None]
    where = str(json_path or html_path or "report")
    report_check.check_document(doc, where, whole=False)
    for p, _ in targets:
        check_target(p, overwrite)
    # Both texts first: a document the page refuses must not leave a rewritten JSON behind.
    bodies = [_json_text(doc, where) if kind == "json" else _page(doc) for _, kind in targets]
    for (p, _), body in zip(targets, bodies, strict=True):
        _write_atomic(p, body)


def _json_text(doc: dict[str, Any], where: str) -> str:
    try:
        return json.dumps(doc, indent=1, allow_nan=False) + "\n"
    except ValueError:  # a NaN or infinity: named by its JSON path
        report_check.non_finite(doc, where)
        raise


def check_target(path: str | Path, overwrite: bool) -> None:
    """A report file may be written at ``path``: its folder exists and it does not (unless overwrite)."""
    path = Path(path)
    if path.is_dir():
        raise LsiError(f"{path}: is a folder; give the report a file name")
    if path.exists() and not overwrite:
        raise OutputExistsError(path)
    if not path.parent.is_dir():
        raise LsiError(f"{path}: cannot write the report, folder {path.parent} does not exist")


def _write_atomic(path: Path, text: str) -> None:
    from lsi_tools.core.atomic import atomic_file

    with atomic_file(path, lock=True) as tmp:
        tmp.write_text(text, encoding="utf-8")


# --------------------------------------------------------------------------- HTML
_CSS = """body{font:14px/1.45 system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:.6em 0 1.2em}td,th{border:1px solid #ccc;padding:2px 8px;text-align:left}
th{background:#f2f2f2}td.n{text-align:right;font-variant-numeric:tabular-nums}caption{text-align:left;
font-weight:600;padding:.3em 0}img{max-width:100%}figure{margin:1em 0}.verdict{padding:.6em 1em;
border-radius:4px}.high{background:#fde0dc}.medium{background:#fff3cd}.low{background:#e2f0d9}
.unknown{background:#eee}.error{color:#b00020}.warning{color:#8a6d00}"""


def _cell(v: Any) -> str:
    if v is None:
        return "<td>-</td>"
    if isinstance(v, str):
        return f"<td>{text(v)}</td>"
    return f'<td class="n">{number(v)}</td>'


def _table(t: dict[str, Any]) -> str:
    cap = f"<caption>{text(t['title'])}</caption>" if t.get("title") else ""
    head = "".join(f"<th>{text(c)}</th>" for c in t["columns"])
    body = "".join("<tr>" + "".join(_cell(v) for v in r) + "</tr>" for r in t["rows"])
    return f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _section(s: dict[str, Any]) -> str:
    parts = [f'<section id="{text(s["id"])}"><h2>{text(s["title"])}</h2>']
    parts += [f"<p>{text(p)}</p>" for p in s.get("text", [])]
    parts += [_table(t) for t in s.get("tables", [])]
    for f in s.get("figures", []):
        title = text(f.get("title", ""))
        parts.append(f'<figure><img alt="{title}" src="{data_uri(f["png_base64"], "png")}">'
                     f"<figcaption>{title}</figcaption></figure>")
    parts.append(render_pictures(s))
    return "\n".join(parts) + "</section>"


def render_html(doc: dict[str, Any]) -> str:
    """One self-contained page: verdict, findings, then every section in order. The document is checked
    first (report_check), and every value is escaped for where it lands (html_safe)."""
    report_check.check_document(doc, "report", whole=False)
    return _page(doc)


def _page(doc: dict[str, Any]) -> str:
    """render_html of a checked document."""
    title = f"lsi validate: {doc.get('root', '')}" + (f" (split {doc['split']})" if doc.get("split") else "")
    body_js = page_scripts(doc)
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{text(title)}</title>"
             f"<style>{_CSS}{PICTURE_CSS}</style></head><body><h1>{text(title)}</h1>"]
    v = doc.get("verdict")
    if v:  # the level is one of a fixed list (checked), so it can name a CSS class
        parts.append(f'<p class="verdict {text(v["level"])}">{text(v["line"])}</p>')
    c = doc.get("counts", {})
    parts.append(f"<p>{'OK' if doc.get('ok') else 'FAILED'}: {number(c.get('error', 0))} error(s), "
                 f"{number(c.get('warning', 0))} warning(s), {number(c.get('info', 0))} note(s)</p>")
    rows = "".join(f'<tr><td class="{text(f["level"])}">{text(f["level"])}</td>'
                   f"<td>{text(f['code'])}</td><td>{text(f['message'])}</td></tr>"
                   for f in doc.get("findings", []))
    parts.append("<h2>Findings</h2><table><thead><tr><th>level</th><th>code</th><th>message</th></tr></thead>"
                 f"<tbody>{rows}</tbody></table>")
    parts += [_section(s) for s in doc.get("sections", [])]
    return "\n".join(parts) + f"\n{body_js}</body></html>\n"


# --------------------------------------------------------------------------- figures
def new_figure(w: float, h: float) -> Any:
    """A matplotlib Figure (w x h inches, Agg canvas, no pyplot state) for a section's picture."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise MissingExtraError("matplotlib", "report") from None
    fig = Figure(figsize=(w, h), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)  # no pyplot: no global figure state, safe in any process
    return fig


def _png(fig: Any) -> str:
    buf = _io.BytesIO()
    with warnings.catch_warnings():  # labels are cut (_label); a figure still too crowded is drawn as it is
        warnings.filterwarnings("ignore", "constrained_layout not applied", UserWarning)
        fig.savefig(buf, format="png")
    return base64.b64encode(buf.getvalue()).decode("ascii")


def label(name: Any, width: int = LABEL_CHARS) -> str:
    """A dataset string as matplotlib text: '$' escaped (no mathtext: '$$' would stop the drawing) and cut
    to ``width`` characters (a long name would squeeze the axes to nothing); the tables keep it whole."""
    s = str(name)
    s = s if len(s) <= width else s[: width - 1] + "\u2026"
    return s.replace("$", r"\$")


def figure_entry(fig: Any, title: str, data: dict[str, Any] | None = None) -> dict[str, Any]:
    """A section's figure entry from a matplotlib Figure (e.g. one made with ``new_figure``)."""
    return {"title": title, "png_base64": _png(fig), **({"data": data} if data is not None else {})}


def draw(plot: dict[str, Any], section: dict[str, Any]) -> dict[str, Any]:
    """One figure entry ({"title", "png_base64", "data"}) from a plot input of a Report."""
    kind = plot["kind"]
    if kind == "map":
        return _map(plot)
    if kind == "hist":
        return _hist(plot)
    if kind == "bars":
        return _bars(plot, section["tables"][plot["table"]])
    raise ValueError(f"unknown plot kind {kind!r}")


def _map(plot: dict[str, Any]) -> dict[str, Any]:
    xy, d, labels = np.asarray(plot["xy"], float), np.asarray(plot["dir"], float), np.asarray(plot["labels"])
    if len(xy):  # a NaN/inf pose is reported as an error already; the map draws the others (its extent must be finite)
        ok = np.isfinite(xy).all(1) & np.isfinite(d.reshape(len(d), -1)).all(1)
        xy, d, labels = xy[ok], d[ok], labels[ok]
        if "latlon" in plot:
            plot = {**plot, "latlon": np.asarray(plot["latlon"], np.float64)[ok]}
    rng = np.random.default_rng(0)
    names = [n for n in (*COLOURS, *sorted(set(labels.tolist()) - set(COLOURS))) if np.any(labels == n)]
    # One sampling rate for all labels keeps the picture's densities true; a small label keeps at
    # least a tenth of the budget so that a few test images do not vanish.
    rate = min(1.0, MAX_MAP_POINTS / max(len(labels), 1))
    shown = {}
    span = float(np.ptp(xy, axis=0).max()) if len(xy) else 1.0
    arrow = max(span, 1e-9) * 0.015  # arrow length in metres: readable at any scale of the map
    ext = np.ptp(xy, axis=0) + 2 * (0.03 * span + arrow) if len(xy) else np.ones(2)
    fig = new_figure(9, float(np.clip(7.0 * ext[1] / max(ext[0], 1e-9) + 1.2, 2.6, 9.0)))  # the data's shape
    ax = fig.add_subplot()
    for n in names:
        rows = np.flatnonzero(labels == n)
        keep = min(len(rows), max(int(round(len(rows) * rate)), MAX_MAP_POINTS // 10))
        if keep < len(rows):  # downsample the picture only: every number in the report uses all rows
            rows = np.sort(rng.choice(rows, keep, replace=False))
        shown[n] = [int(len(rows)), int(np.sum(labels == n))]
        ax.scatter(xy[rows, 0], xy[rows, 1], s=6, c=COLOURS.get(n, "#8c564b"), label=label(f"{n} ({shown[n][1]})"),
                   linewidths=0, zorder=3 if n == "test" else 2)
        k = rows[:: max(1, len(rows) * len(names) // MAX_ARROWS)]
        ax.quiver(xy[k, 0], xy[k, 1], d[k, 0], d[k, 1], color=COLOURS.get(n, "#8c564b"), angles="xy",
                  scale_units="xy", scale=1.0 / arrow, width=0.0015, headwidth=3, alpha=0.6, zorder=1)
    if len(xy):  # equal aspect on tight limits: the axes box takes the data's shape, no empty range
        pad = 0.03 * span + arrow
        ax.set(xlim=(xy[:, 0].min() - pad, xy[:, 0].max() + pad), ylim=(xy[:, 1].min() - pad, xy[:, 1].max() + pad))
    ax.set_aspect("equal", adjustable="box")
    grid = "latlon" in plot and draw_graticule(ax, xy, np.asarray(plot["latlon"], np.float64))
    ax.set_xlabel("x (m)" + ("; dashed: latitude and longitude (deg)" if grid else ""))
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0, fontsize=8, markerscale=2)
    ax.set_title("Camera positions from above, arrows = viewing direction")
    total = sum(v[1] for v in shown.values())
    drawn = sum(v[0] for v in shown.values())
    title = "Top-down map" + (f" (showing {drawn} of {total} images)" if drawn < total else "")
    return {"title": title, "png_base64": _png(fig), "data": {"shown_of_total": shown, "latlon_graticule": grid}}


def _hist(plot: dict[str, Any]) -> dict[str, Any]:
    v = np.asarray(plot["values"], np.float64)
    v = v[np.isfinite(v)]
    counts, edges = np.histogram(v, bins=40) if len(v) else (np.zeros(0, int), np.zeros(0))
    fig = new_figure(8, 3.6)
    ax = fig.add_subplot()
    if len(v):
        ax.stairs(counts, edges, fill=True, color=COLOURS["test"], alpha=0.8)
    if plot.get("mark") is not None:
        ax.axvline(plot["mark"], color="k", ls="--", lw=1, label=f"near-duplicate bound {plot['mark']:g} m")
        ax.legend(fontsize=8)
    ax.set_xlabel(plot.get("xlabel", ""))
    ax.set_ylabel("test images")
    return {"title": plot["title"], "png_base64": _png(fig),
            "data": {"bin_edges": [round(float(e), 4) for e in edges], "counts": counts.tolist()}}


def _bars(plot: dict[str, Any], table: dict[str, Any]) -> dict[str, Any]:
    cols = table["columns"][1:-1]  # key column first, 'all' last
    rows = sorted(table["rows"], key=lambda r: -r[-1])[:MAX_BARS]
    fig = new_figure(8, max(2.0, 0.28 * len(rows) + 1.2))
    ax = fig.add_subplot()
    left = np.zeros(len(rows))
    # Two names cut to the same label would share one bar: a cut label keeps its rank to stay distinct.
    names = [label(r[0]) if len(str(r[0])) <= LABEL_CHARS else f"{label(r[0], LABEL_CHARS - 4)} #{i + 1}"
             for i, r in enumerate(rows)]
    for j, c in enumerate(cols):
        val = np.array([r[1 + j] for r in rows], float)
        ax.barh(names, val, left=left, color=COLOURS.get(c, "#8c564b"), label=label(c))
        left += val
    ax.invert_yaxis()
    ax.set_xlabel("images")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0, fontsize=8)  # beside the bars
    more = f" (largest {MAX_BARS} of {len(table['rows'])})" if len(table["rows"]) > MAX_BARS else ""
    return {"title": plot["title"] + more, "png_base64": _png(fig)}
