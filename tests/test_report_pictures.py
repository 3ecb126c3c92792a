"""The validation page's pictures: sample strips, nearest test/train pairs, and the 3-D view (its script run
under node with a stand-in canvas, where node is installed; a real-browser check is not made here)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess

import pytest
from kit import lsi

NODE_HARNESS = r"""
const fs = require('fs');
const page = fs.readFileSync(process.argv[process.argv.length - 1], "utf8");
const data = [...page.matchAll(/<script type="application\/json" class="view3d-data">([\s\S]*?)<\/script>/g)];
const code = [...page.matchAll(/<script>([\s\S]*?)<\/script>/g)].map(m => m[1]).join('\n');
const calls = {fill: 0, inside: 0, colours: new Set(), listeners: []};
function el(tag) {
  const e = {tag, children: [], className: '', style: {}, appendChild(c) { this.children.push(c); },
             addEventListener(n, f) { calls.listeners.push(n); },
             setAttribute(k, v) { this[k] = v; calls.attrs = (calls.attrs || 0) + 1; }};
  if (tag === 'canvas') {
    e.getContext = () => { const g = {
      fillRect(x, y, w, h) { if (w === 3) { calls.fill++; calls.colours.add(g.fillStyle);
        if (x >= 0 && y >= 0 && x <= e.width && y <= e.height) calls.inside++; } },
      beginPath() {}, moveTo() {}, lineTo() {}, stroke() {}, fillStyle: '', strokeStyle: ''}; return g; };
  }
  return e;
}
const boxes = data.map(() => el('div'));
global.document = {createElement: el, createTextNode: (t) => ({text: t}),
  querySelectorAll: () => data.map((m, i) => ({textContent: m[1].replace(/<\\\//g, '</'),
                                               previousElementSibling: boxes[i]}))};
global.window = {addEventListener(n) { calls.listeners.push(n); }};
eval(code);
console.log(JSON.stringify({views: data.length, fill: calls.fill, inside: calls.inside,
  colours: [...calls.colours], listeners: calls.listeners, legend: boxes.map(b => b.children[1].children.length)}));
"""


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    pytest.importorskip("matplotlib")
    pytest.importorskip("PIL")
    pytest.importorskip("trimesh")
    pytest.importorskip("open3d")
    from lsi_tools.synth import synthesize

    tmp = tmp_path_factory.mktemp("pictures")
    r = synthesize(tmp / "cap", locations=6, image_size=(40, 30), seed=2).root
    assert lsi("convert", "rig", "--rig", r / "rig.yaml", "--trajectory", r / "trajectory.txt", "--images",
               r / "images.txt", tmp / "ds", "-q").code == 0
    assert lsi("split", tmp / "ds", "--name", "rnd", "--mode", "random", "--test-fraction", "0.34", "--seed", "1",
               "-q").code == 0
    res = lsi("validate", tmp / "ds", "--split", "rnd", "--html", tmp / "r.html", "--json", tmp / "r.json", "-q")
    assert res.code == 0, res.err
    return tmp / "r.html", json.loads((tmp / "r.json").read_text())


def test_the_page_embeds_sample_images_pairs_and_a_3d_view(page):
    html_path, doc = page
    text = html_path.read_text()
    assert len(re.findall(r'src="data:image/jpeg;base64,', text)) >= 12
    pictures = next(s for s in doc["sections"] if s["id"] == "pictures")
    titles = [s["title"] for s in pictures["images"]]
    assert titles[0].startswith("train: 6 of") and any(t.startswith("test:") for t in titles)
    pairs = pictures["images"][-1]["items"]
    assert titles[-1].startswith("Test images nearest") and len(pairs) % 2 == 0 and pairs
    assert pairs[0]["caption"].startswith("test ") and pairs[1]["caption"].startswith("nearest train ")
    view = pictures["view3d"]
    assert sum(len(t["x"]) for t in view["traces"]) == view["shown_of_total"][1] == 36
    assert text.count("class=\"view3d-data\"") == 1 and text.count("view3d-canvas") == 1  # the viewer, once
    assert len(text) < 1_000_000


def test_the_3d_view_draws_every_camera_under_node(page):
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed: the 3-D view's script is not run")
    html_path, doc = page
    out = subprocess.run([node, "-e", NODE_HARNESS, str(html_path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    view = next(s for s in doc["sections"] if s["id"] == "pictures")["view3d"]
    assert got["views"] == 1 and got["fill"] == got["inside"] == 36  # every camera drawn inside the canvas
    assert set(got["colours"]) == {t["color"] for t in view["traces"]}
    assert {"mousedown", "mousemove", "wheel"} <= set(got["listeners"])
    assert got["legend"] == [len(view["traces"])]
