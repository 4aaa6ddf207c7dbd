"""AssetError and the typed, key-tracking reader of one TOML table (_Fields): every message names the
file, the field and why."""

from __future__ import annotations

import json
import math
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .limits import MAX_COORD, MAX_RADIANCE, NAME_RE

# --------------------------------------------------------------------------- errors


class AssetError(Exception):
    """A bad asset file: ``str()`` is ``"<path>: field '<field>': <why>"``.

    ``field`` may be ``None`` for whole-file problems (missing file, malformed
    TOML); the message is then ``"<path>: <why>"``.
    """

    def __init__(self, path: str | Path, field: str | None, why: str):
        self.path = str(path)
        self.field = field
        self.why = why
        super().__init__(str(self))

    def __str__(self) -> str:
        if self.field is None:
            return f"{self.path}: {self.why}"
        return f"{self.path}: field '{self.field}': {self.why}"

    def __reduce__(self):  # picklable despite the custom __init__
        return (AssetError, (self.path, self.field, self.why))


# --------------------------------------------------------------------------- helpers


def _display(path: Path, base: Path) -> str:
    try:
        return path.absolute().relative_to(base.absolute()).as_posix()
    except ValueError:
        return path.as_posix()


def _display_base(zone_root: Path) -> Path:
    parent = zone_root.parent
    if parent.name == "zones":
        return parent.parent
    return parent


def validate_name(name: str, what: str = "name") -> str | None:
    """None if ``name`` is a valid zone/time-of-day name, else why not."""
    if not isinstance(name, str) or not NAME_RE.match(name):
        return (
            f"{name!r} is not a valid {what} (lower-case letters, digits, '_' and '-', "
            "starting with a letter or digit, at most 64 characters)"
        )
    return None


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"the string {json.dumps(value)}"
    if isinstance(value, int):
        return f"the integer {value}"
    if isinstance(value, float):
        return f"the number {value!r}"
    if isinstance(value, list):
        return f"an array of {len(value)}"
    if isinstance(value, dict):
        return "a table"
    return f"a {type(value).__name__}"


def _fmt(x: float) -> str:
    return f"{x:g}"


class _Fields:
    """Typed access to one TOML table that tracks which keys were used."""

    def __init__(self, path: str, table: Mapping[str, Any], prefix: str = ""):
        self.path = path
        self.table = table
        self.prefix = prefix
        self.used: set[str] = set()

    def name(self, key: str) -> str:
        return f"{self.prefix}{key}"

    def error(self, key: str, why: str) -> AssetError:
        return AssetError(self.path, self.name(key), why)

    def has(self, key: str) -> bool:
        return key in self.table

    def raw(self, key: str, default: Any = ..., required: bool = True) -> Any:
        self.used.add(key)
        if key in self.table:
            return self.table[key]
        if default is not ...:
            return default
        raise self.error(key, "is required")

    def expect(self, *keys: str) -> _Fields:
        """Reject unknown keys right away (before 'is required' errors hide a typo)."""
        for key in self.table:
            if key not in keys:
                raise self.error(key, "unknown field")
        return self

    def finish(self) -> None:
        """Reject keys nobody asked for (typos must not fall back to defaults)."""
        for key in self.table:
            if key not in self.used:
                raise self.error(key, "unknown field")

    def sub(self, key: str, required: bool = True) -> _Fields | None:
        if key not in self.table:
            self.used.add(key)
            if required:
                raise self.error(key, "is required (a table)")
            return None
        value = self.raw(key)
        if not isinstance(value, dict):
            raise self.error(key, f"expected a table, got {_describe(value)}")
        return _Fields(self.path, value, f"{self.prefix}{key}.")

    def number(self, key: str, default: Any = ..., lo: float | None = None,
               hi: float | None = None, lo_open: bool = False, hi_open: bool = False) -> float:
        v = self.raw(key, default)
        return _check_number(v, lambda why: self.error(key, why), lo, hi, lo_open, hi_open)

    def integer(self, key: str, default: Any = ..., lo: int | None = None,
                hi: int | None = None) -> int:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(key, f"expected an integer, got {_describe(v)}")
        if lo is not None and v < lo:
            raise self.error(key, f"{v} is less than {lo}")
        if hi is not None and v > hi:
            raise self.error(key, f"{v} is greater than {hi}")
        return v

    def boolean(self, key: str, default: Any = ...) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise self.error(key, f"expected true or false, got {_describe(v)}")
        return v

    def string(self, key: str, default: Any = ...) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str):
            raise self.error(key, f"expected a string, got {_describe(v)}")
        return v

    def vec3(self, key: str, default: Any = ..., *, kind: str = "position") -> tuple[float, float, float]:
        v = self.raw(key, default)
        what = {
            "position": "an array of 3 finite numbers",
            "color": "an array of 3 non-negative finite numbers (linear RGB)",
            "direction": "an array of 3 finite numbers, not all zero",
        }[kind]
        if not isinstance(v, (list, tuple)) or len(v) != 3:
            raise self.error(key, f"expected {what}, got {_describe(v)}")
        out = []
        for i, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise self.error(key, f"expected {what}, element {i} is {_describe(x)}")
            x = float(x)
            if not math.isfinite(x):
                raise self.error(key, f"expected {what}, element {i} is {x!r}")
            if kind == "color" and x < 0:
                raise self.error(key, f"expected {what}, element {i} is negative ({_fmt(x)})")
            if kind == "color" and x > MAX_RADIANCE:
                raise self.error(key, f"element {i} ({_fmt(x)}) is absurdly large")
            if kind == "position" and abs(x) > MAX_COORD:
                raise self.error(key, f"element {i} ({_fmt(x)}) is more than {_fmt(MAX_COORD)} m from the origin")
            out.append(x)
        if kind == "direction" and not any(out):
            raise self.error(key, "must not be the zero vector")
        return (out[0], out[1], out[2])

    def array_of_tables(self, key: str) -> list[_Fields]:
        v = self.raw(key, [])
        if not isinstance(v, list):
            raise self.error(key, f"expected an array of tables ([[{self.name(key)}]]), got {_describe(v)}")
        out = []
        for i, item in enumerate(v):
            if not isinstance(item, dict):
                raise AssetError(self.path, f"{self.name(key)}[{i}]",
                                 f"expected a table, got {_describe(item)}")
            out.append(_Fields(self.path, item, f"{self.name(key)}[{i}]."))
        return out


def _check_number(v: Any, err, lo=None, hi=None, lo_open=False, hi_open=False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise err(f"expected a number, got {_describe(v)}")
    x = float(v)
    if not math.isfinite(x):
        raise err(f"expected a finite number, got {v!r}")
    if lo is not None and (x < lo or (lo_open and x == lo)):
        raise err(f"{_fmt(x)} must be {'greater than' if lo_open else 'at least'} {_fmt(lo)}")
    if hi is not None and (x > hi or (hi_open and x == hi)):
        raise err(f"{_fmt(x)} must be {'less than' if hi_open else 'at most'} {_fmt(hi)}")
    return x


def _read_toml(path: Path, shown: str) -> dict:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise AssetError(shown, None, "file not found") from None
    except IsADirectoryError:
        raise AssetError(shown, None, "is a folder, expected a file") from None
    except OSError as e:
        raise AssetError(shown, None, f"cannot read: {e.strerror or e}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise AssetError(shown, None, f"not valid UTF-8 (byte {e.start})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        msg = str(e)
        m = re.search(r"line (\d+)", msg)
        if m:
            lines = text.splitlines()
            n = int(m.group(1))
            if 1 <= n <= len(lines):
                snippet = lines[n - 1].strip()
                if len(snippet) > 60:
                    snippet = snippet[:57] + "..."
                msg += f": {snippet!r}"
        raise AssetError(shown, None, f"invalid TOML: {msg}") from None


def _resolve_inside(root: Path, rel: str, err) -> Path:
    """Resolve ``rel`` against ``root``; it must stay inside ``root``."""
    if not rel:
        raise err("is empty")
    if "\\" in rel:
        raise err(f"{rel!r}: use '/' as the path separator")
    if "\0" in rel:
        raise err(f"{rel!r}: contains a NUL character")
    p = Path(rel)
    if p.is_absolute():
        raise err(f"{rel!r} is an absolute path; paths are relative to the zone folder")
    full = (root / p).resolve()
    if not full.is_relative_to(root.resolve()):
        raise err(f"{rel!r} points outside the zone folder")
    return full
