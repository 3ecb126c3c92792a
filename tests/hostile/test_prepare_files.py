"""Hostile images and interrupted runs for ``lsi prepare``: pixel bombs refused from the header (peak < 1 GB),
decoder failures as one line, memory independent of the worker count, a cache that is resumable for real
(every file left is whole and checked; a rerun renders only the missing or damaged ones; kill -9 then a rerun
gives the bytes of a clean run) and cache names that fit NAME_MAX."""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import pyarrow as pa
import pytest

pytest.importorskip("torch")
cv2 = pytest.importorskip("cv2")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from hostile_kit import assert_one_line, run_cli  # noqa: E402
from torch_fakes import image_dataset, smooth_image, write_rgb  # noqa: E402

import lsi_tools.torch.prepare_work as work  # noqa: E402
from lsi_tools.torch.prepare import prepare  # noqa: E402
from lsi_tools.torch.prepare_work import cache_dir, cache_name, cached_path  # noqa: E402


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png_claiming(w: int, h: int) -> bytes:
    """A small, well-formed PNG whose header claims w x h RGB pixels (its data is one compressed block)."""
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", zlib.compress(b"\0" * 100_000, 9))
            + _chunk(b"IEND", b""))


def jpeg_claiming(w: int, h: int) -> bytes:
    sof = b"\xff\xc0" + struct.pack(">HBHHB", 17, 8, h, w, 3) + b"\x01\x11\x00\x02\x11\x00\x03\x11\x00"
    return b"\xff\xd8" + sof + b"\xff\xda\x00\x02" + b"\x00" * 1000 + b"\xff\xd9"


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def count_renders(monkeypatch):
    calls: list[Path] = []
    real = work.render

    def counted(src, *a):
        calls.append(src)
        return real(src, *a)

    monkeypatch.setattr(work, "render", counted)
    return calls


@pytest.mark.parametrize("bomb", ["six 30000x30000 PNGs", "a 10^10-pixel PNG", "a 65000x65000 JPEG"])
def test_pixel_bombs_are_refused_from_the_header(tmp_path, bomb):
    ext = ".jpg" if "JPEG" in bomb else ".png"
    root = image_dataset(tmp_path, ["train"] * 6, h=16, w=16, ext=ext)
    data = {"six 30000x30000 PNGs": png_claiming(30000, 30000), "a 10^10-pixel PNG": png_claiming(100000, 100000),
            "a 65000x65000 JPEG": jpeg_claiming(65000, 65000)}[bomb]
    victims = sorted((root / "images").iterdir()) if "six" in bomb else [sorted((root / "images").iterdir())[3]]
    for p in victims:
        p.write_bytes(data)
    res = run_cli("prepare", root, "--workers", "4", "-q")
    assert_one_line(res, victims[0].name, "LSI_LIMIT_PIXELS")
    assert res.peak_mb < 1024, res.peak_mb
    for p in cache_dir(root, 256).rglob("*.png"):  # whatever is left is whole
        assert work.cached_ok(p, 256)


@pytest.mark.parametrize("damage", ["truncated jpeg", "truncated png", "garbage png", "crc png", "not an image",
                                    "empty"])
def test_a_broken_image_is_one_line_without_decoder_chatter(tmp_path, damage):
    ext = ".jpg" if "jpeg" in damage else ".png"
    root = image_dataset(tmp_path, ["train"] * 3, h=40, w=48, ext=ext,
                         images=[smooth_image(40, 48, i) for i in range(3)])
    victim = root / "images" / f"00001{ext}"
    good = victim.read_bytes()
    bad = {"truncated jpeg": good[: len(good) // 2], "truncated png": good[: len(good) // 2],
           "garbage png": good[:33] + _chunk(b"IDAT", os.urandom(3000)) + _chunk(b"IEND", b""),
           "crc png": good[:40] + bytes([good[40] ^ 1]) + good[41:],
           "not an image": b"GIF89a" + b"\0" * 100, "empty": b""}[damage]
    victim.write_bytes(bad)
    res = run_cli("prepare", root, "--workers", "2", "-q")
    assert_one_line(res, "00001", code=1)
    assert "libpng" not in res.err and "JPEG" not in res.err.split(":")[0]


def test_a_failed_run_leaves_whole_files_and_a_rerun_renders_only_the_rest(tmp_path, count_renders):
    from lsi_tools.core.errors import LsiError

    imgs = [smooth_image(30, 40, i) for i in range(12)]
    root = image_dataset(tmp_path / "a", ["train"] * 12, h=30, w=40, images=imgs)
    clean = image_dataset(tmp_path / "b", ["train"] * 12, h=30, w=40, images=imgs)
    victim = root / "images" / "00007.png"
    good = victim.read_bytes()
    victim.write_bytes(good[:100])
    with pytest.raises(LsiError, match="00007"):
        prepare(root, 16, workers=1)
    left = list(cache_dir(root, 16).rglob("*.png"))
    assert 0 < len(left) < 12 and all(work.cached_ok(p, 16) for p in left)
    victim.write_bytes(good)
    count_renders.clear()
    res = prepare(root, 16, workers=3)
    assert len(count_renders) == 12 - len(left) == res.written and res.skipped == len(left)
    prepare(clean, 16, workers=1)
    assert _files(cache_dir(root, 16)) == _files(cache_dir(clean, 16))
    # damaged by someone else: cut short, one bit flipped, another size in its place -> exactly those redone
    files = sorted(cache_dir(root, 16).rglob("*.png"))
    files[0].write_bytes(files[0].read_bytes()[:-10])
    b = bytearray(files[1].read_bytes())
    b[len(b) // 2] ^= 0x10
    files[1].write_bytes(bytes(b))
    ok, buf = cv2.imencode(".png", imgs[2][:20, :20])
    files[2].write_bytes(buf.tobytes())
    count_renders.clear()
    assert prepare(root, 16, workers=2).written == 3 and len(count_renders) == 3
    assert _files(cache_dir(root, 16)) == _files(cache_dir(clean, 16))


def test_kill_9_mid_prepare_then_a_rerun_gives_the_bytes_of_a_clean_run(tmp_path):
    n = 80
    imgs = [smooth_image(300, 400, i) for i in range(n)]
    root = image_dataset(tmp_path / "a", ["train"] * n, h=300, w=400, images=imgs)
    clean = image_dataset(tmp_path / "b", ["train"] * n, h=300, w=400, images=imgs)
    out = cache_dir(root, 64)
    stale = out / "images" / ".00003.png.png.tmp-999999-0123abcd"  # a dead writer's temporary (pid 999999)
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"half")
    p = subprocess.Popen([sys.executable, "-m", "lsi_tools.cli", "prepare", str(root), "--size", "64",
                          "--workers", "1", "-q"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while len(list(out.rglob("0*.png"))) < 5 and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.02)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    assert len(list(out.rglob("0*.png"))) < n, "finished before the kill: make the run longer"
    res = run_cli("prepare", root, "--size", "64", "-q")
    assert res.code == 0, res.err
    assert run_cli("prepare", clean, "--size", "64", "-q").code == 0
    assert _files(out) == _files(cache_dir(clean, 64))
    assert not stale.exists()


def test_memory_of_prepare_does_not_grow_with_its_workers(tmp_path):
    # Under a 12.5-megapixel limit, PNGs of 12 megapixels (about 100 MB each while decoded and scaled): four
    # threads decode one at a time, as one thread does (without the budget, four at once: about +100 MB).
    root = image_dataset(tmp_path, ["train"] * 4, h=3000, w=4000)
    env = {"LSI_LIMIT_PIXELS": "12500000"}
    peaks = {}
    for w in (1, 4):
        res = run_cli("prepare", root, "--workers", w, "-q", env=env)
        assert res.code == 0, res.err
        peaks[w] = res.peak_mb
        for p in cache_dir(root, 256).rglob("*.png"):
            p.unlink()
    assert peaks[4] < peaks[1] + 40, peaks


def test_a_long_image_name_is_cached_under_a_name_that_fits(tmp_path):
    long = "x" * 248 + ".png"  # 252 bytes: fine as an image, 256 with the cache's '.png'
    other = "x" * 248 + ".jpg"
    first = image_dataset(tmp_path, ["train"] * 2, h=20, w=20)
    from frames_factory import minimal_manifest

    from lsi_tools.core.io import ImageTransfer, read_dataset, write_dataset

    frames = read_dataset(first).frames
    dests = [f"images/{long}", f"images/{other}"]
    write_rgb(tmp_path / "src" / other, smooth_image(20, 20, 3))
    frames = frames.set_column(frames.schema.get_field_index("image_path"), "image_path", pa.array(dests))
    root = tmp_path / "long"
    write_dataset(root, frames, minimal_manifest(),
                  images=ImageTransfer([tmp_path / "src" / "00000.png", tmp_path / "src" / other], dests, "copy"))
    assert prepare(root, 16).written == 2
    a, b = cached_path(root, 16, f"images/{long}"), cached_path(root, 16, f"images/{other}")
    assert a.is_file() and b.is_file() and a != b
    assert len(a.name.encode()) <= 255 and a.name.startswith("x" * 200) and a.name.endswith(".png")
    assert cache_name("short.jpg") == "short.jpg.png"  # names that fit keep the old rule
    assert cache_name("é" * 127 + ".png").encode().__len__() <= 255  # cut at a character, not inside one
    assert prepare(root, 16).written == 0
