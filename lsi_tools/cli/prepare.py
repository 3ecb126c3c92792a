"""``lsi prepare``: not built yet (its issue is open); registers nothing until it is."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    return None
