"""What every converter shares: the chunk it yields, the CLI option helper, and the run that writes OUT.

A converter is a frozen dataclass whose fields are its CLI options (declared with ``option``). Its
``frames()`` yields ``FrameChunk``s (columns of many rows at once, never a Python object per pose), and
``manifest()`` (called after ``frames()`` is exhausted) returns its part of dataset.json. Validation,
image transfer and the atomic write happen once, in ``lsi_tools.core.io``.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import pyarrow as pa

from lsi_tools.core.errors import LsiError, SourceLayoutError
from lsi_tools.core.io import Dataset, ImageTransfer, write_dataset
from lsi_tools.core.schema import build_frames

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FrameChunk:
    """Columns for n rows. ``image_sources`` are absolute source paths aligned with the rows (None where a
    row has no image); ``columns['image_path']`` holds where each image goes inside OUT. ``depth_sources``
    and ``columns['depth_path']`` work the same way for depth maps."""

    columns: dict[str, Any]
    image_sources: Sequence[Path | str | None] | None = None
    depth_sources: Sequence[Path | str | None] | None = None  # -> columns['depth_path'], transferred alike
    headers_read: bool = False  # sizes came from the images' own headers (io then need not read them again)


class Converter(Protocol):
    def frames(self) -> Iterator[FrameChunk]: ...

    def manifest(self) -> dict[str, Any]: ...


def option(help: str, *, flag: str | None = None, choices: Sequence[str] | None = None,
           positional: bool = False, repeat: bool = False, default: Any = dataclasses.MISSING,
           type: Callable[[str], Any] | None = None) -> Any:
    """A converter field that is also a CLI option. ``repeat`` collects ``--flag A --flag B`` into a tuple.

    A field without a default becomes a required ``--flag`` (type ``Path`` unless ``type`` says otherwise);
    ``type`` also overrides the type taken from the default (e.g. ``float`` for a default of ``None``).
    """
    meta = {"help": help, "flag": flag, "choices": choices, "positional": positional, "repeat": repeat,
            "type": type}
    if repeat and default is dataclasses.MISSING:
        default = ()
    return dataclasses.field(default=default, metadata=meta)


def scene_dirs(src: Path, requested: Sequence[str], known: Sequence[str], marker: str, what: str
               ) -> list[tuple[str, Path]]:
    """(scene, folder) pairs of a multi-scene release: SRC itself when it holds ``marker`` (one scene folder
    given directly) and no scene was requested, else the requested scenes or every known one present."""
    if not src.is_dir():
        raise SourceLayoutError(src, None, f"a {what} folder", "no such folder")
    if (src / marker).is_file() and not requested:
        return [(src.name, src)]
    wanted = tuple(requested) or tuple(s for s in known if (src / s).is_dir())
    if not wanted:
        raise SourceLayoutError(src, None, f"scene folders ({', '.join(known)})", "none")
    missing = [s for s in wanted if not (src / s).is_dir()]
    if missing:
        raise LsiError(f"{src}: no folder for scene(s) {', '.join(missing)}")
    return [(s, src / s) for s in dict.fromkeys(wanted)]


def run_conversion(conv: Converter, out: str | Path, *, images: str = "link", overwrite: bool = False,
                   command: str | None = None, on_chunk: Callable[[int], None] | None = None) -> Dataset:
    """Collect a converter's chunks, then validate and write OUT in one atomic step."""
    log.info("converting with %s into %s", type(conv).__name__, out)
    tables: list[pa.Table] = []
    sources: list[Path | str | None] = []
    depth: list[Path | str | None] = []
    verify: list[bool] = []
    for chunk in conv.frames():
        t = build_frames(chunk.columns)
        tables.append(t)
        sources.extend(chunk.image_sources if chunk.image_sources is not None else [None] * t.num_rows)
        depth.extend(chunk.depth_sources if chunk.depth_sources is not None else [None] * t.num_rows)
        verify.extend([not chunk.headers_read] * t.num_rows)
        if on_chunk is not None:
            on_chunk(t.num_rows)
    frames = pa.concat_tables(tables) if tables else build_frames({}, 0)
    manifest = conv.manifest()
    have = [i for i, s in enumerate(sources) if s is not None]
    have_depth = [i for i, s in enumerate(depth) if s is not None]
    if images == "none" or not (have or have_depth):
        for col in ("image_path", "depth_path"):
            frames = frames.set_column(frames.schema.get_field_index(col), col, pa.nulls(frames.num_rows, pa.string()))
        transfer = None
    else:
        dests = frames.column("image_path").to_pylist()
        ddests = frames.column("depth_path").to_pylist()
        transfer = ImageTransfer([sources[i] for i in have], [dests[i] for i in have], images,  # type: ignore[misc]
                                 [depth[i] for i in have_depth], [ddests[i] for i in have_depth],  # type: ignore[misc]
                                 [verify[i] for i in have])
    return write_dataset(out, frames, manifest, overwrite=overwrite, images=transfer, command=command)
