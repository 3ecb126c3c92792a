"""The report's pictures: sample images per split, the test images nearest to training ones beside those
training images, and an interactive 3-D view of the cameras that works offline inside the page.

``pictures_plot`` collects the inputs during validation (like the other plot inputs of a Report, they stay
out of the JSON); ``add_pictures`` turns them into section fields when the report is drawn:

    "images": [{"title": str, "items": [{"caption": str, "jpeg_base64": str}]}],   # one strip per group
    "view3d": {"traces": [{"name", "color", "x", "y", "z"}], "rays": {...}, "shown_of_total": [n, N]}

``render_pictures`` writes their HTML; ``page_scripts`` adds, once per page, a small orbit viewer written
here (a 2-D canvas, about 2 kB; plotly's library alone would be 4.8 MB, the whole budget). Thumbnails are small JPEGs
(longest side ``THUMB_PX``), turned upright by ``upright_quarter_turns``; coordinates are rounded to
centimetres and at most ``MAX_3D_POINTS`` cameras are drawn, so a 10k-image page stays under ~5 MB.
"""

from __future__ import annotations

import base64
import io as _io
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from lsi_tools.core.errors import LsiError
from lsi_tools.core.geometry import optical_axis
from lsi_tools.core.imagesize import image_size
from lsi_tools.core.limits import check_pixels
from lsi_tools.core.schema import pose_arrays
from lsi_tools.validate.html_safe import data_uri, json_script, number, text

THUMB_PX = 128
PER_SPLIT = 6          # sample images per split label
PAIRS = 6              # test images nearest to a training image, each beside it
MAX_3D_POINTS = 20_000
MAX_RAYS = 2_000
# The split colours of every figure of the report (the maps and bars in report.py take them from here).
COLOURS = {"train": "#1f77b4", "test": "#d62728", "val": "#2ca02c", "buffer": "#9a9a9a", "(none)": "#d9d9d9",
           "frames": "#333333"}


def pictures_plot(frames: pa.Table, root: Path, labels: np.ndarray, test_rows: np.ndarray,
                  nearest_train_rows: np.ndarray, nearest_m: np.ndarray) -> dict[str, Any]:
    """Inputs of the pictures section (``labels``: per row, '' outside the split)."""
    q, t = pose_arrays(frames)
    order = np.argsort(nearest_m, kind="stable")[:PAIRS]
    return {"section": "pictures", "kind": "pictures", "root": Path(root), "t": t, "axis": optical_axis(q),
            "labels": np.where(labels == "", "(none)", labels).astype(str),
            "paths": frames.column("image_path").to_pylist(), "ids": frames.column("image_id").to_pylist(),
            "turns": frames.column("upright_quarter_turns").to_pylist(),
            "pairs": [(int(test_rows[k]), int(nearest_train_rows[k]), float(nearest_m[k])) for k in order]}


def thumbnail(path: Path, turns: int | None) -> str | None:
    """A small upright JPEG of the image as base64, or None when it cannot be shown (see ``_thumb``)."""
    return _thumb(path, turns)[0]


def _thumb(path: Path, turns: int | None) -> tuple[str | None, str | None]:
    """(base64 JPEG, None), or (None, why not). The header is read first and an image over the pixel limit
    is never decoded (a few bytes can claim 10^10 pixels); any decoder failure is a reason, not a crash."""
    try:
        from PIL import Image
    except ImportError:
        return None, None
    if not path.is_file():
        return None, None  # a missing image is an error of the image checks already
    try:
        w, h = image_size(path)
        check_pixels(path, w, h)
    except LsiError as e:
        return None, str(e)
    try:
        with warnings.catch_warnings():  # Pillow's bomb warning: our own pixel limit was checked above
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                im.thumbnail((THUMB_PX, THUMB_PX))
                arr = np.rot90(np.asarray(im.convert("RGB")), k=int(turns or 0) % 4)
    except Exception as e:  # noqa: BLE001 -- a thumbnail is optional: any decoder failure only skips it
        return None, f"{path}: cannot be decoded ({type(e).__name__}: {str(e)[:80]})"
    buf = _io.BytesIO()
    Image.fromarray(np.ascontiguousarray(arr)).save(buf, format="JPEG", quality=75)
    return base64.b64encode(buf.getvalue()).decode("ascii"), None


def _item(plot: dict[str, Any], row: int, caption: str) -> dict[str, str] | None:
    p = plot["paths"][row]
    if p is None:
        return None
    b64, why = _thumb(plot["root"] / p, plot["turns"][row])
    if why is not None:
        plot.setdefault("not_shown", []).append(why)
    return None if b64 is None else {"caption": caption, "jpeg_base64": b64}


def _strips(plot: dict[str, Any]) -> list[dict[str, Any]]:
    labels, ids = plot["labels"], plot["ids"]
    strips = []
    for label in (n for n in COLOURS if n != "(none)" and np.any(labels == n)):
        rows = np.flatnonzero(labels == label)
        pick = rows[np.linspace(0, len(rows) - 1, min(PER_SPLIT, len(rows))).round().astype(int)]
        items = [it for r in pick if (it := _item(plot, int(r), ids[r])) is not None]
        if items:
            strips.append({"title": f"{label}: {len(items)} of {len(rows)} images", "items": items})
    pairs = []
    for te, tr, d in plot["pairs"]:
        a, b = _item(plot, te, f"test {ids[te]}"), _item(plot, tr, f"nearest train {ids[tr]} ({d:.2f} m)")
        if a is not None and b is not None:
            pairs += [a, b]
    if pairs:
        strips.append({"title": "Test images nearest to a training image, each beside that training image",
                       "items": pairs})
    return strips


def _view3d(plot: dict[str, Any]) -> dict[str, Any]:
    t, labels, axis = plot["t"], plot["labels"], plot["axis"]
    n = len(t)
    keep = np.arange(n) if n <= MAX_3D_POINTS else np.sort(
        np.random.default_rng(0).choice(n, MAX_3D_POINTS, replace=False))
    traces = []
    for label in dict.fromkeys(labels[keep].tolist()):
        rows = keep[labels[keep] == label]
        traces.append({"name": f"{label} ({int(np.sum(labels == label))})", "color": COLOURS.get(label, "#8c564b"),
                       **{k: np.round(t[rows, i], 2).tolist() for i, k in enumerate("xyz")}})
    span = float(np.ptp(t, axis=0).max()) if n else 1.0
    r = keep[:: max(1, len(keep) // MAX_RAYS)]
    tip = t[r] + axis[r] * 0.03 * max(span, 1e-9)
    seg = np.full((len(r) * 3, 3), np.nan)
    seg[0::3], seg[1::3] = t[r], tip
    rays = {k: [None if np.isnan(v) else round(float(v), 2) for v in seg[:, i]] for i, k in enumerate("xyz")}
    return {"traces": traces, "rays": rays, "shown_of_total": [int(len(keep)), int(n)]}


def add_pictures(section: dict[str, Any], plot: dict[str, Any]) -> None:
    """Fill ``section``'s ``images`` and ``view3d`` (and say so in its text when no image could be shown)
    from the inputs of ``pictures_plot``."""
    section["images"], section["view3d"] = _strips(plot), _view3d(plot)
    bad = list(dict.fromkeys(plot.get("not_shown", [])))
    if bad:
        more = f"; and {len(bad) - 3} more" if len(bad) > 3 else ""
        section["text"] = [*section.get("text", []), f"{len(bad)} image(s) not shown: {'; '.join(bad[:3])}{more}"]
    if not section["images"]:
        section["text"] = [*section.get("text", []), "No image could be shown: the dataset has no readable "
                           "images (poses only), or Pillow ([3d] extra) is not installed."]


def render_pictures(section: dict[str, Any]) -> str:
    """HTML of a section's image strips and 3-D view (empty when it has neither); ``section`` is checked
    (report_check), and every value goes through html_safe."""
    parts = []
    for strip in section.get("images", []):
        cells = "".join(f'<figure class="thumb"><img alt="{text(it["caption"])}" '
                        f'src="{data_uri(it["jpeg_base64"], "jpeg")}"><figcaption>'
                        f'{text(it["caption"])}</figcaption></figure>' for it in strip["items"])
        parts.append(f'<h3>{text(strip["title"])}</h3><div class="strip">{cells}</div>')
    v = section.get("view3d")
    if v:
        shown, total = v.get("shown_of_total", [0, 0])
        note = f" (showing {number(shown)} of {number(total)} cameras)" if shown < total else ""
        parts.append(f'<h3>Cameras in 3-D{note}: drag to turn, scroll to zoom</h3><div class="view3d" '
                     f'id="view3d-{text(section["id"])}"></div>'
                     f'<script type="application/json" class="view3d-data">{json_script(_viewer_data(v))}</script>')
    return "\n".join(parts)


def _viewer_data(v: dict[str, Any]) -> dict[str, Any]:
    """What the viewer reads, and only that (checked fields; any other key of the JSON stays out of the page)."""
    return {"traces": [{k: t[k] for k in ("name", "color", "x", "y", "z")} for t in v["traces"]],
            "rays": {k: v["rays"][k] for k in "xyz"}, "shown_of_total": v.get("shown_of_total", [0, 0])}


# A small orbit viewer on a 2-D canvas: orthographic projection, drag to turn, wheel to zoom. No library, so
# the page stays small and opens offline; the legend is HTML beside the canvas, never over the points. After
# each draw the canvas carries data-drawn = the cameras that landed inside it (the browser test reads it).
_DRAW_JS = """(function(){document.querySelectorAll('script.view3d-data').forEach(function(s){
var d=JSON.parse(s.textContent),box=s.previousElementSibling,cv=document.createElement('canvas'),
lg=document.createElement('div');cv.width=760;cv.height=540;cv.className='view3d-canvas';lg.className='legend';
box.appendChild(cv);box.appendChild(lg);var P=[],lo=[1e300,1e300,1e300],hi=[-1e300,-1e300,-1e300];
d.traces.forEach(function(t){var n=t.x.length,a=new Float64Array(3*n);for(var i=0;i<n;i++){
a[3*i]=t.x[i];a[3*i+1]=t.y[i];a[3*i+2]=t.z[i];for(var k=0;k<3;k++){lo[k]=Math.min(lo[k],a[3*i+k]);
hi[k]=Math.max(hi[k],a[3*i+k]);}}P.push(a);var e=document.createElement('div'),
sw=document.createElement('span');sw.style.background=t.color;e.appendChild(sw);
e.appendChild(document.createTextNode(t.name));lg.appendChild(e);});
var c=[0,1,2].map(function(k){return P.length?(lo[k]+hi[k])/2:0;}),
r=Math.max(1e-9,Math.max.apply(null,[0,1,2].map(function(k){return P.length?hi[k]-lo[k]:1;}))),
yaw=-0.6,pitch=1.0,zoom=1,g=cv.getContext('2d');
function pr(x,y,z){x-=c[0];y-=c[1];z-=c[2];var cy=Math.cos(yaw),sy=Math.sin(yaw),cp=Math.cos(pitch),
sp=Math.sin(pitch),u=cy*x-sy*y,v=sy*x+cy*y,w=cp*v-sp*z,s=zoom*0.9*Math.min(cv.width,cv.height)/r;
return [cv.width/2+s*u,cv.height/2-s*(sp*v+cp*z)];}
function draw(){g.fillStyle='#fff';g.fillRect(0,0,cv.width,cv.height);g.strokeStyle='rgba(80,80,80,.5)';
g.beginPath();var R=d.rays;for(var i=0;i+1<R.x.length;i+=3){if(R.x[i]===null)continue;
var a=pr(R.x[i],R.y[i],R.z[i]),b=pr(R.x[i+1],R.y[i+1],R.z[i+1]);g.moveTo(a[0],a[1]);g.lineTo(b[0],b[1]);}
g.stroke();var shown=0;P.forEach(function(a,k){g.fillStyle=d.traces[k].color;for(var i=0;i<a.length;i+=3){
var q=pr(a[i],a[i+1],a[i+2]);g.fillRect(q[0]-1.5,q[1]-1.5,3,3);if(q[0]>=0&&q[0]<=cv.width&&q[1]>=0&&
q[1]<=cv.height)shown++;}});cv.setAttribute('data-drawn',shown);}
var drag=null;cv.addEventListener('mousedown',function(e){drag=[e.clientX,e.clientY];});
window.addEventListener('mouseup',function(){drag=null;});
window.addEventListener('mousemove',function(e){if(!drag)return;yaw+=(e.clientX-drag[0])*0.01;
pitch=Math.max(-3.1,Math.min(3.1,pitch+(e.clientY-drag[1])*0.01));drag=[e.clientX,e.clientY];draw();});
cv.addEventListener('wheel',function(e){e.preventDefault();zoom*=Math.exp(-e.deltaY*0.001);draw();},
{passive:false});draw();});})();"""

PICTURE_CSS = (".strip{display:flex;flex-wrap:wrap;gap:6px}.thumb{margin:0;width:132px;font-size:11px;"
               "overflow-wrap:anywhere}.thumb img{max-width:128px;max-height:128px;display:block}"
               ".view3d{display:flex;gap:8px;align-items:flex-start}.view3d canvas{border:1px solid #ccc;"
               "cursor:grab;max-width:100%}.legend{font-size:12px}.legend span{display:inline-block;width:10px;"
               "height:10px;margin-right:4px}")


def page_scripts(doc: dict[str, Any]) -> str:
    """The viewer's code, once, when a section of ``doc`` has a 3-D view (else an empty string)."""
    return f"<script>{_DRAW_JS}</script>" if any(s.get("view3d") for s in doc.get("sections", [])) else ""


def draw_graticule(ax: Any, xy: np.ndarray, latlon: np.ndarray) -> bool:
    """Dashed lines of constant latitude and longitude over a map in world metres, labelled in degrees.

    lat/lon come from the frames themselves through an affine fit on (x, y); over a building or a town a
    projected CRS is affine to far below the labels' 1e-5 deg. Where the fit is not that good (a tilted
    geo-reference, where height matters) or the cameras lie on a line, no graticule is drawn (returns False).
    """
    ok = np.isfinite(latlon).all(axis=1)
    a = np.c_[xy[ok], np.ones(int(ok.sum()))]
    if ok.sum() < 3 or np.linalg.matrix_rank(a) < 3:
        return False
    coef, *_ = np.linalg.lstsq(a, latlon[ok], rcond=None)
    if np.abs(a @ coef - latlon[ok]).max() > 1e-6:
        return False
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    gx, gy = np.meshgrid(np.linspace(x0, x1, 40), np.linspace(y0, y1, 40))
    grid = np.c_[gx.ravel(), gy.ravel(), np.ones(gx.size)] @ coef
    for k, name in ((0, "lat"), (1, "lon")):
        cs = ax.contour(gx, gy, grid[:, k].reshape(gx.shape), levels=4, colors="#8a8a8a", linewidths=0.6,
                        linestyles="dashed", zorder=0)
        ax.clabel(cs, fmt=lambda v, n=name: f"{n} {v:.5f}", fontsize=6)
    return True
