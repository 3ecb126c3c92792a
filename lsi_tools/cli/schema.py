"""``lsi schema [--json]``: the frame-table schema, as a table or as the JSON kept in schemas/."""

from __future__ import annotations

import argparse
import json

from lsi_tools.cli._console import out, stdout


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("schema", help="show the frame-table schema")
    p.add_argument("--json", action="store_true", help="print the schema as JSON (as in schemas/)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lsi_tools.core.schema import FRAME_COLUMNS, SCHEMA_VERSION, schema_json

    if args.json:
        stdout.write(json.dumps(schema_json(), indent=2) + "\n")
        return 0
    from rich.table import Table

    table = Table(title=f"frames.parquet (schema {SCHEMA_VERSION})")
    for col in ("column", "arrow type", "null", "unit", "meaning"):
        table.add_column(col, overflow="fold")  # fold, never cut: the text is the documentation
    for c in FRAME_COLUMNS:
        table.add_row(c.name, str(c.type), "yes" if c.nullable else "no", c.unit, c.doc)
    out.print(table)
    return 0
