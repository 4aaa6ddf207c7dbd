"""Content hashes of a zone's input files (names and bytes)."""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from pathlib import Path

# --------------------------------------------------------------------------- hashing


def sha256_file(path: Path | str) -> str:
    """Hex sha256 of one file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def content_hash(paths: Iterable[Path | str], root: Path | str | None = None) -> str:
    """One sha256 over several files: names (relative to ``root`` if given) and contents.

    Order-independent (entries are sorted by name) and duplicate-free, so the
    same set of files always gives the same hash.
    """
    entries: dict[str, str] = {}
    for p in paths:
        p = Path(p)
        name = p.name if root is None else _rel_posix(p, Path(root))
        entries[name] = sha256_file(p)
    h = hashlib.sha256()
    for name in sorted(entries):
        h.update(name.encode("utf-8") + b"\0" + entries[name].encode("ascii") + b"\n")
    return h.hexdigest()


def _rel_posix(p: Path, root: Path) -> str:
    try:
        return p.resolve().relative_to(root.resolve()).as_posix()
    except ValueError:
        return p.as_posix()
