"""Merging the mappings of a file that ``extends`` another (scenes, launch files)."""

from __future__ import annotations


def merged(base: dict, over: dict) -> dict:
    """``over`` merged into a copy of ``base``: nested mappings key by key, the rest replaced."""
    out = dict(base)
    for key, value in over.items():
        out[key] = merged(out[key], value) if isinstance(value, dict) and isinstance(
            out.get(key), dict) else value
    return out
