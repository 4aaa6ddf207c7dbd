"""Zone folders and lighting files: loading, validation, hashing (docs/asset-format.md).

Everything is validated before anything is baked.  Every problem raises
:class:`AssetError`, whose message names the file, the field and why, e.g.::

    zones/harbour/zone.toml: field 'resolution': 500 is not a power of two

File paths in messages are shown relative to the zone folder's parent
(``harbour/zone.toml``), or relative to the asset repository when the zone sits
in a folder called ``zones`` (``zones/harbour/zone.toml``).  Paths that point
outside the zone folder are shown as written in the file.

The loaded objects are frozen dataclasses.  :meth:`Zone.job_zone` and
:meth:`Lighting.to_job` convert them into the physical form of
docs/job-format.md.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import struct
import tomllib
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

__all__ = [
    "AssetError",
    "Bounds",
    "Datum",
    "BakeSettings",
    "GeometryFile",
    "Zone",
    "Sun",
    "Sky",
    "PointLight",
    "SpotLight",
    "Lighting",
    "NAME_RE",
    "GEOMETRY_EXTENSIONS",
    "SKY_EXTENSIONS",
    "QUALITIES",
    "load_zone",
    "load_lighting",
    "list_times_of_day",
    "validate_name",
    "sha256_file",
    "content_hash",
    "sun_direction",
    "jobs_per_product",
    "MIN_TILE_SIZE",
    "MAX_JOBS_PER_BAKE",
]

NAME_RE = re.compile(r"^[a-z0-9][a-z0-9_-]{0,63}$")
GEOMETRY_EXTENSIONS = (".glb", ".gltf", ".obj")
SKY_EXTENSIONS = (".exr", ".hdr")
QUALITIES = ("preview", "final")

MIN_RESOLUTION = 8
MAX_RESOLUTION = 8192
MAX_EXTENT = 100_000.0  # metres: largest bounds size, largest |height|
MAX_COORD = 1.0e7  # metres: largest |coordinate| anywhere
MAX_SAMPLES = 1 << 20
#: Bounds on the work one bake creates (docs/asset-format.md, "Limits"): a job of fewer texels
#: costs more in lease, upload and bookkeeping than it bakes, and the job count bounds what
#: one submission makes the scheduler store and track.  The scheduler may set a lower or
#: higher job limit (BAKEFARM_MAX_JOBS_PER_BAKE); ``bakefarm validate`` uses this default.
MIN_TILE_SIZE = 8
MAX_JOBS_PER_BAKE = 20_000
MAX_BOUNCES = 1024
MAX_SUN_RADIUS = 20.0  # degrees (the real sun: 0.27); the baker accepts up to 0.5 rad
MAX_POWER = 1.0e12  # W
MAX_RADIANCE = 1.0e9  # W/(m^2 sr) or W/m^2; beyond this it is a typo

_GLB_MAGIC = b"glTF"
_GLB_CHUNK_JSON = 0x4E4F534A
_GLB_CHUNK_BIN = 0x004E4942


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


# --------------------------------------------------------------------------- data


@dataclass(frozen=True)
class Bounds:
    x0: float
    z0: float
    x1: float
    z1: float

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def depth(self) -> float:
        return self.z1 - self.z0

    def to_job(self) -> dict:
        return {"x0": self.x0, "z0": self.z0, "x1": self.x1, "z1": self.z1}


@dataclass(frozen=True)
class Datum:
    crs: str
    origin: tuple[float, float, float]


@dataclass(frozen=True)
class BakeSettings:
    seed: int = 1
    ao_radius: float = 10.0
    max_bounces: int = 64
    include_direct: bool = False
    min_valid_fraction: float = 0.05
    tile_size: int = 128

    def to_job(self) -> dict:
        """The ``settings`` block of a job."""
        return {
            "max_bounces": self.max_bounces,
            "include_direct": self.include_direct,
            "ao_radius": self.ao_radius,
        }


@dataclass(frozen=True)
class GeometryFile:
    """One geometry file of a zone.

    ``rel`` is the path relative to the zone folder (POSIX form), ``path`` the
    absolute path, ``deps`` further files it references (glTF buffers and
    images, OBJ material libraries), all absolute and inside the zone folder.
    """

    rel: str
    path: Path
    sha256: str
    deps: tuple[Path, ...] = ()


@dataclass(frozen=True)
class Zone:
    name: str
    root: Path  # absolute zone folder
    resolution: int
    levels: tuple[float, ...]
    bounds: Bounds
    geometry: tuple[GeometryFile, ...]
    datum: Datum | None = None
    bake: BakeSettings = field(default_factory=BakeSettings)
    quality: tuple[tuple[str, int], ...] = (("preview", 16), ("final", 256))
    display_base: Path | None = None  # folder that error/display paths are relative to
    sha256: str = ""  # sha256 of zone.toml
    levels_auto: bool = False  # levels = "auto": heights picked from the geometry (bakefarm.placement)
    resolution_auto: bool = False  # resolution = "auto": from the zone size

    @property
    def toml_path(self) -> Path:
        return self.root / "zone.toml"

    @property
    def num_levels(self) -> int:
        return len(self.levels)

    def level_size(self, level: int) -> int:
        """Texels a side of level ``level``."""
        if not 0 <= level < 64:
            raise ValueError(f"bad level {level}")
        return max(1, self.resolution >> level)

    def samples(self, quality: str) -> int:
        q = dict(self.quality)
        if quality not in q:
            raise ValueError(f"unknown quality {quality!r} (expected one of {', '.join(q)})")
        return q[quality]

    def display(self, path: Path | str) -> str:
        return _display(Path(path), self.display_base or self.root.parent)

    def input_files(self) -> list[Path]:
        """zone.toml, every geometry file and everything they reference."""
        files = [self.toml_path]
        for g in self.geometry:
            files.append(g.path)
            files.extend(g.deps)
        return files

    def geometry_hash(self) -> str:
        """Content hash of zone.toml plus all geometry (what ao/height depend on)."""
        return content_hash(self.input_files(), root=self.root)

    def job_zone(self) -> dict:
        """The ``zone`` block of a job (docs/job-format.md)."""
        return {
            "name": self.name,
            "bounds": self.bounds.to_job(),
            "resolution": self.resolution,
            "levels": [float(h) for h in self.levels],
            "geometry": [{"path": str(g.path), "sha256": g.sha256} for g in self.geometry],
        }


@dataclass(frozen=True)
class Sun:
    azimuth: float  # degrees clockwise from north
    elevation: float  # degrees above the horizon
    irradiance: float  # W/m^2
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    angular_radius: float = 0.0  # degrees

    def direction(self) -> tuple[float, float, float]:
        return sun_direction(self.azimuth, self.elevation)

    def to_job(self) -> dict:
        return {
            "direction": list(self.direction()),
            "irradiance": [self.irradiance * c for c in self.color],
            "angular_radius": math.radians(self.angular_radius),
        }


@dataclass(frozen=True)
class Sky:
    type: str  # "constant" | "gradient" | "envmap"
    radiance: tuple[float, float, float] | None = None
    zenith: tuple[float, float, float] | None = None
    horizon: tuple[float, float, float] | None = None
    ground: tuple[float, float, float] | None = None
    path: Path | None = None  # absolute envmap path
    rel: str | None = None  # envmap path as written (relative to the zone folder)
    scale: float = 1.0
    rotation: float = 0.0  # degrees about +y
    sha256: str | None = None  # of the envmap file

    def to_job(self) -> dict:
        if self.type == "constant":
            return {"type": "constant", "radiance": list(self.radiance)}
        if self.type == "gradient":
            return {
                "type": "gradient",
                "zenith": list(self.zenith),
                "horizon": list(self.horizon),
                "ground": list(self.ground),
            }
        return {
            "type": "envmap",
            "path": str(self.path),
            "scale": self.scale,
            "rotation": math.radians(self.rotation),
        }


@dataclass(frozen=True)
class PointLight:
    position: tuple[float, float, float]
    power: float  # W
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def to_job(self) -> dict:
        k = self.power / (4.0 * math.pi)
        return {"position": list(self.position), "intensity": [k * c for c in self.color]}


@dataclass(frozen=True)
class SpotLight:
    position: tuple[float, float, float]
    direction: tuple[float, float, float]
    power: float  # W inside the cone
    outer_angle: float  # degrees
    inner_angle: float  # degrees
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def to_job(self) -> dict:
        cos_outer = math.cos(math.radians(self.outer_angle))
        cos_inner = math.cos(math.radians(self.inner_angle))
        k = self.power / (2.0 * math.pi * (1.0 - cos_outer))
        n = math.sqrt(sum(d * d for d in self.direction))
        return {
            "position": list(self.position),
            "direction": [d / n for d in self.direction],
            "intensity": [k * c for c in self.color],
            "cos_outer": cos_outer,
            "cos_inner": cos_inner,
        }


@dataclass(frozen=True)
class Lighting:
    name: str  # time of day
    path: Path  # absolute path of the lighting file
    sky: Sky
    sun: Sun | None = None
    point_lights: tuple[PointLight, ...] = ()
    spot_lights: tuple[SpotLight, ...] = ()
    sha256: str = ""  # of the lighting file

    def input_files(self) -> list[Path]:
        files = [self.path]
        if self.sky.path is not None:
            files.append(self.sky.path)
        return files

    def to_job(self) -> dict:
        """The ``lighting`` block of a job (docs/job-format.md), physical units."""
        out: dict[str, Any] = {}
        if self.sun is not None:
            out["sun"] = self.sun.to_job()
        out["sky"] = self.sky.to_job()
        out["point_lights"] = [p.to_job() for p in self.point_lights]
        out["spot_lights"] = [s.to_job() for s in self.spot_lights]
        return out


def sun_direction(azimuth_deg: float, elevation_deg: float) -> tuple[float, float, float]:
    """Unit vector towards the sun; azimuth clockwise from north (-z), east = +x."""
    az = math.radians(azimuth_deg)
    el = math.radians(elevation_deg)
    return (math.cos(el) * math.sin(az), math.sin(el), -math.cos(el) * math.cos(az))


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

    def expect(self, *keys: str) -> "_Fields":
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

    def sub(self, key: str, required: bool = True) -> "_Fields | None":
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

    def array_of_tables(self, key: str) -> list["_Fields"]:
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


# --------------------------------------------------------------------------- geometry


def _check_gltf_json(doc: Any, err, gpath: Path, root: Path, shown_base: Path) -> list[Path]:
    """Check a glTF JSON document; return the external files it references."""
    if not isinstance(doc, dict):
        raise err("JSON", "the glTF JSON is not an object")
    asset = doc.get("asset")
    if not isinstance(asset, dict) or not isinstance(asset.get("version"), str):
        raise err("asset.version", "missing (not a glTF 2.0 document)")
    if not asset["version"].startswith("2."):
        raise err("asset.version", f"{asset['version']!r} is not glTF 2.x")
    deps: list[Path] = []
    for group in ("buffers", "images"):
        items = doc.get(group, [])
        if not isinstance(items, list):
            raise err(group, "expected an array")
        for i, item in enumerate(items):
            if not isinstance(item, dict):
                raise err(f"{group}[{i}]", "expected an object")
            uri = item.get("uri")
            if uri is None:
                continue
            if not isinstance(uri, str):
                raise err(f"{group}[{i}].uri", "expected a string")
            if uri.startswith("data:"):
                continue
            if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*://", uri):
                raise err(f"{group}[{i}].uri", f"{uri!r}: only relative file URIs are supported")
            rel = urllib.parse.unquote(uri)
            base_rel = gpath.parent.relative_to(root.resolve()).as_posix()
            joined = rel if base_rel in ("", ".") else f"{base_rel}/{rel}"
            dep = _resolve_inside(root, joined, lambda why, f=f"{group}[{i}].uri": err(f, why))
            if not dep.is_file():
                raise err(f"{group}[{i}].uri", f"{uri!r}: file not found")
            deps.append(dep)
    return deps


def _check_geometry_file(gpath: Path, root: Path, shown_base: Path) -> list[Path]:
    """Quick sanity check of one geometry file; returns referenced files."""
    shown = _display(gpath, shown_base)

    def err(fieldname, why):
        return AssetError(shown, fieldname, why)

    ext = gpath.suffix.lower()
    try:
        size = gpath.stat().st_size
        with open(gpath, "rb") as f:
            if ext == ".glb":
                head = f.read(20)
                if len(head) < 12 or head[:4] != _GLB_MAGIC:
                    raise err("header", "not a binary glTF file (missing 'glTF' magic)")
                version, length = struct.unpack_from("<II", head, 4)
                if version != 2:
                    raise err("header", f"binary glTF version {version}, expected 2")
                if length != size:
                    raise err("header", f"declares {length} bytes but the file has {size} (truncated?)")
                if len(head) < 20:
                    raise err("JSON chunk", "missing")
                clen, ctype = struct.unpack_from("<II", head, 12)
                if ctype != _GLB_CHUNK_JSON:
                    raise err("JSON chunk", "the first chunk is not JSON")
                if 20 + clen > size:
                    raise err("JSON chunk", f"length {clen} runs past the end of the file")
                raw = f.read(clen)
                try:
                    doc = json.loads(raw.decode("utf-8"))
                except (UnicodeDecodeError, json.JSONDecodeError) as e:
                    raise err("JSON chunk", f"does not parse: {e}") from None
                return _check_gltf_json(doc, err, gpath, root, shown_base)
            if ext == ".gltf":
                raw = f.read()
                try:
                    doc = json.loads(raw.decode("utf-8"))
                except (UnicodeDecodeError, json.JSONDecodeError) as e:
                    raise err("JSON", f"does not parse: {e}") from None
                return _check_gltf_json(doc, err, gpath, root, shown_base)
            # OBJ: find material libraries
            deps = []
            for lineno, line in enumerate(f, 1):
                if not line.startswith(b"mtllib"):
                    continue
                parts = line.split(None, 1)
                if parts[0] != b"mtllib" or len(parts) < 2:
                    continue
                try:
                    name = parts[1].decode("utf-8").strip()
                except UnicodeDecodeError:
                    raise err(f"mtllib (line {lineno})", "not valid UTF-8") from None
                base_rel = gpath.parent.relative_to(root.resolve()).as_posix()
                joined = name if base_rel in ("", ".") else f"{base_rel}/{name}"
                dep = _resolve_inside(root, joined, lambda why, n=lineno: err(f"mtllib (line {n})", why))
                if not dep.is_file():
                    raise err(f"mtllib (line {lineno})", f"{name!r}: file not found")
                deps.append(dep)
            return deps
    except OSError as e:
        raise err("file", f"cannot read: {e.strerror or e}") from None


# --------------------------------------------------------------------------- zone


def load_zone(zone_dir: Path | str, *, max_jobs: int = MAX_JOBS_PER_BAKE) -> Zone:
    """Load and validate ``zone_dir/zone.toml`` and the zone's geometry files.  ``max_jobs``:
    the most jobs one product of the zone may cut into (:data:`MAX_JOBS_PER_BAKE`)."""
    given = Path(zone_dir)
    root = Path(os.path.abspath(given))
    if not root.exists():
        raise AssetError(given.as_posix(), None, "zone folder not found")
    if not root.is_dir():
        raise AssetError(given.as_posix(), None, "is not a folder")
    base = _display_base(root)
    name = root.name
    toml_path = root / "zone.toml"
    shown = _display(toml_path, base)
    why = validate_name(name, "zone name")
    if why:
        raise AssetError(_display(root, base), "name", f"zone folder {why}")
    doc = _read_toml(toml_path, shown)
    t = _Fields(shown, doc).expect("resolution", "levels", "level_count", "geometry", "bounds", "datum",
                                   "bake", "quality")

    resolution_auto = t.has("resolution") and t.table["resolution"] == "auto"
    if resolution_auto:
        t.raw("resolution")
        resolution = MAX_RESOLUTION  # checked against the real value once the bounds are known
    else:
        if isinstance(t.table.get("resolution"), str):
            raise t.error("resolution", f"expected an integer (a power of two) or \"auto\", got {_describe(t.table['resolution'])}")
        resolution = t.integer("resolution")
        if resolution <= 0 or resolution & (resolution - 1):
            raise t.error("resolution", f"{resolution} is not a power of two")
        if not MIN_RESOLUTION <= resolution <= MAX_RESOLUTION:
            raise t.error("resolution", f"{resolution} is outside {MIN_RESOLUTION}..{MAX_RESOLUTION}")
    max_levels = resolution.bit_length()  # log2(R) + 1

    raw_levels = t.raw("levels")
    levels_auto = raw_levels == "auto"
    level_count = None
    if t.has("level_count"):
        if not levels_auto:
            raise t.error("level_count", 'only applies to levels = "auto" (a list of heights has its own count)')
        level_count = t.integer("level_count", lo=1, hi=max_levels)
    if levels_auto:
        raw_levels = [0.0]  # placeholder: the heights come from the geometry below
    elif not isinstance(raw_levels, list):
        raise t.error("levels", f'expected an array of heights in metres or "auto", got {_describe(raw_levels)}')
    if not raw_levels:
        raise t.error("levels", "is empty (at least one slice height is needed)")
    if len(raw_levels) > max_levels:
        raise t.error("levels", f"has {len(raw_levels)} entries but a {resolution}x{resolution} "
                                f"mip chain holds at most {max_levels} levels")
    levels: list[float] = []
    for i, h in enumerate(raw_levels):
        x = _check_number(h, lambda why, i=i: AssetError(shown, f"levels[{i}]", why),
                          -MAX_EXTENT, MAX_EXTENT)
        if levels and x <= levels[-1]:
            raise t.error("levels", f"heights must strictly increase: levels[{i}] = {_fmt(x)} "
                                    f"follows {_fmt(levels[-1])}")
        levels.append(x)

    b = t.sub("bounds").expect("x0", "z0", "x1", "z1")
    x0 = b.number("x0", lo=-MAX_COORD, hi=MAX_COORD)
    z0 = b.number("z0", lo=-MAX_COORD, hi=MAX_COORD)
    x1 = b.number("x1", lo=-MAX_COORD, hi=MAX_COORD)
    z1 = b.number("z1", lo=-MAX_COORD, hi=MAX_COORD)
    b.finish()
    for a0, a1, k0, k1 in ((x0, x1, "x0", "x1"), (z0, z1, "z0", "z1")):
        if a1 <= a0:
            raise b.error(k1, f"{k1} = {_fmt(a1)} must be greater than {k0} = {_fmt(a0)}")
        if a1 - a0 > MAX_EXTENT:
            raise b.error(k1, f"size {k1} - {k0} = {_fmt(a1 - a0)} m exceeds {_fmt(MAX_EXTENT)} m")
    bounds = Bounds(x0, z0, x1, z1)

    datum = None
    d = t.sub("datum", required=False)
    if d is not None:
        d.expect("crs", "origin")
        crs = d.string("crs")
        if not crs.strip():
            raise d.error("crs", "is empty")
        origin = d.vec3("origin", [0.0, 0.0, 0.0], kind="position")
        d.finish()
        datum = Datum(crs, origin)

    bake = BakeSettings()
    bk = t.sub("bake", required=False)
    if bk is not None:
        bk.expect(*BakeSettings.__dataclass_fields__)
        bake = BakeSettings(
            seed=bk.integer("seed", bake.seed, lo=0, hi=(1 << 63) - 1),
            ao_radius=bk.number("ao_radius", bake.ao_radius, lo=0.0, hi=MAX_EXTENT, lo_open=True),
            max_bounces=bk.integer("max_bounces", bake.max_bounces, lo=1, hi=MAX_BOUNCES),
            include_direct=bk.boolean("include_direct", bake.include_direct),
            min_valid_fraction=bk.number("min_valid_fraction", bake.min_valid_fraction, lo=0.0, hi=1.0),
            tile_size=bk.integer("tile_size", bake.tile_size, lo=1, hi=MAX_RESOLUTION),
        )
        if bake.tile_size < MIN_TILE_SIZE:
            raise bk.error("tile_size", f"{bake.tile_size} is smaller than {MIN_TILE_SIZE}: a job of fewer than "
                                        f"{MIN_TILE_SIZE}x{MIN_TILE_SIZE} texels costs more to lease and upload "
                                        "than it bakes")
        bk.finish()

    quality = dict(Zone.__dataclass_fields__["quality"].default)
    q = t.sub("quality", required=False)
    if q is not None:
        q.expect(*QUALITIES)
        for qname in QUALITIES:
            sub = q.sub(qname, required=False)
            if sub is not None:
                sub.expect("samples")
                quality[qname] = sub.integer("samples", quality[qname], lo=1, hi=MAX_SAMPLES)
                sub.finish()
        q.finish()

    geometry = _zone_geometry(t, root, shown, base)
    t.finish()

    if resolution_auto:
        from .placement import auto_resolution

        resolution = auto_resolution((x0, z0, x1, z1))
        max_levels = resolution.bit_length()
        if level_count is not None and level_count > max_levels:
            raise t.error("level_count", f"{level_count} is more than the {max_levels} levels of the "
                                         f"{resolution}x{resolution} mip chain resolution = \"auto\" chose")
    if levels_auto:
        from .placement import DEFAULT_LEVEL_COUNT, auto_levels_cached

        n = level_count if level_count is not None else min(DEFAULT_LEVEL_COUNT, max_levels)
        try:
            levels = list(auto_levels_cached(tuple((g.path, g.sha256) for g in geometry),
                                             (x0, z0, x1, z1), resolution, n))
        except AssetError as e:  # placement names the absolute path: show it as every other error
            raise AssetError(_display(Path(e.path), base), e.field, e.why) from None
        # the same bounds as written heights: absurd geometry heights (1e38 m) gave equal levels
        if not all(abs(h) <= MAX_EXTENT for h in levels) or any(b <= a for a, b in zip(levels, levels[1:])):
            raise t.error("levels", f'"auto" placed {", ".join(_fmt(h) for h in levels)} from the geometry: '
                                    f"levels must increase and lie within +-{_fmt(MAX_EXTENT)} m "
                                    "(are the geometry's heights in metres?)")

    jobs = jobs_per_product(resolution, len(levels), bake.tile_size)
    if jobs > max_jobs:
        fits = next(t for t in (1 << k for k in range(3, 15)) if jobs_per_product(resolution, len(levels), t)
                    <= max_jobs) if jobs_per_product(resolution, len(levels), resolution) <= max_jobs else None
        hint = f": use tile_size >= {fits}" if fits else ": use fewer levels or a smaller resolution"
        raise AssetError(shown, "bake.tile_size",
                         f"tile_size {bake.tile_size} at resolution {resolution} with {len(levels)} levels cuts "
                         f"a bake into {jobs:,} jobs, more than the {max_jobs:,} one bake may have{hint}")

    return Zone(
        name=name,
        root=root,
        resolution=resolution,
        levels=tuple(levels),
        bounds=bounds,
        geometry=geometry,
        datum=datum,
        bake=bake,
        quality=tuple((k, quality[k]) for k in QUALITIES),
        display_base=base,
        sha256=sha256_file(toml_path),
        levels_auto=levels_auto,
        resolution_auto=resolution_auto,
    )


def jobs_per_product(resolution: int, levels: int, tile_size: int) -> int:
    """Jobs of one product baked at every level (irradiance, ao: the most of any product),
    counted without planning them: level k is ``resolution >> k`` texels a side, cut into
    ceil(size / tile_size)^2 tiles (bakefarm.plan.tiles_for)."""
    return sum(((max(1, resolution >> k) + tile_size - 1) // tile_size) ** 2 for k in range(levels))


def _zone_geometry(t: _Fields, root: Path, shown: str, base: Path) -> tuple[GeometryFile, ...]:
    entries: list[tuple[str, str]] = []  # (field name, relative path)
    if t.has("geometry"):
        raw = t.raw("geometry")
        if not isinstance(raw, list):
            raise t.error("geometry", f"expected an array of paths, got {_describe(raw)}")
        for i, rel in enumerate(raw):
            if not isinstance(rel, str):
                raise AssetError(shown, f"geometry[{i}]", f"expected a path string, got {_describe(rel)}")
            entries.append((f"geometry[{i}]", rel))
    else:
        t.raw("geometry", None)
        gdir = root / "geometry"
        if gdir.is_dir():
            for p in sorted(gdir.iterdir(), key=lambda p: p.name):
                if p.suffix.lower() in GEOMETRY_EXTENSIONS and p.is_file():
                    entries.append(("geometry", f"geometry/{p.name}"))

    out: list[GeometryFile] = []
    seen: dict[Path, str] = {}
    for fname, rel in entries:
        def err(why, fname=fname):
            return AssetError(shown, fname, why)

        full = _resolve_inside(root, rel, err)
        if full.suffix.lower() not in GEOMETRY_EXTENSIONS:
            raise err(f"{rel!r}: unsupported geometry type {full.suffix or '(no extension)'!r} "
                      f"(expected {', '.join(GEOMETRY_EXTENSIONS)})")
        if not full.exists():
            raise err(f"{rel!r}: file not found")
        if not full.is_file():
            raise err(f"{rel!r}: is not a file")
        if full in seen:
            raise err(f"{rel!r} is listed twice (also as {seen[full]})")
        seen[full] = fname
        deps = _check_geometry_file(full, root, base)
        out.append(GeometryFile(
            rel=full.relative_to(root.resolve()).as_posix(),
            path=full,
            sha256=sha256_file(full),
            deps=tuple(deps),
        ))
    return tuple(out)


# --------------------------------------------------------------------------- lighting


def list_times_of_day(zone: Zone) -> list[str]:
    """Names of the zone's lighting files (``lighting/<name>.toml``), sorted."""
    ldir = zone.root / "lighting"
    if not ldir.is_dir():
        return []
    names = []
    for p in sorted(ldir.iterdir(), key=lambda p: p.name):
        if p.suffix != ".toml" or not p.is_file():
            continue
        why = validate_name(p.stem, "time-of-day name")
        if why:
            raise AssetError(zone.display(p), "name", why)
        names.append(p.stem)
    return names


def load_lighting(zone: Zone, tod: str) -> Lighting:
    """Load and validate ``lighting/<tod>.toml`` of ``zone``."""
    path = zone.root / "lighting" / f"{tod}.toml"
    why = validate_name(tod, "time-of-day name")
    if why:
        raise AssetError(zone.display(zone.root / "lighting"), "name", why)
    shown = zone.display(path)
    if not path.exists():
        avail = []
        try:
            avail = list_times_of_day(zone)
        except AssetError:
            pass
        hint = f" (available: {', '.join(avail)})" if avail else " (the zone has no lighting files)"
        raise AssetError(shown, None, "file not found" + hint)
    doc = _read_toml(path, shown)
    t = _Fields(shown, doc).expect("sun", "sky", "point_lights", "spot_lights")

    sun = None
    s = t.sub("sun", required=False)
    if s is not None:
        s.expect("azimuth", "elevation", "irradiance", "color", "angular_radius")
        sun = Sun(
            azimuth=s.number("azimuth", lo=-360.0, hi=360.0),
            elevation=s.number("elevation", lo=-90.0, hi=90.0),
            irradiance=s.number("irradiance", lo=0.0, hi=MAX_RADIANCE),
            color=s.vec3("color", [1.0, 1.0, 1.0], kind="color"),
            angular_radius=s.number("angular_radius", 0.0, lo=0.0, hi=MAX_SUN_RADIUS),
        )
        s.finish()

    k = t.sub("sky")
    sky_type = k.string("type")
    sky_fields = {
        "constant": ("radiance",),
        "gradient": ("zenith", "horizon", "ground"),
        "envmap": ("path", "scale", "rotation"),
    }
    if sky_type in sky_fields:
        k.expect("type", *sky_fields[sky_type])
    if sky_type == "constant":
        sky = Sky("constant", radiance=k.vec3("radiance", kind="color"))
    elif sky_type == "gradient":
        sky = Sky("gradient",
                  zenith=k.vec3("zenith", kind="color"),
                  horizon=k.vec3("horizon", kind="color"),
                  ground=k.vec3("ground", kind="color"))
    elif sky_type == "envmap":
        rel = k.string("path")
        full = _resolve_inside(zone.root, rel, lambda why: k.error("path", why))
        if full.suffix.lower() not in SKY_EXTENSIONS:
            raise k.error("path", f"{rel!r}: unsupported sky map type {full.suffix or '(none)'!r} "
                                  f"(expected {', '.join(SKY_EXTENSIONS)})")
        if not full.is_file():
            raise k.error("path", f"{rel!r}: file not found")
        _check_envmap(full, lambda why: k.error("path", f"{rel!r}: {why}"))
        sky = Sky("envmap", path=full, rel=rel,
                  scale=k.number("scale", 1.0, lo=0.0, hi=MAX_RADIANCE),
                  rotation=k.number("rotation", 0.0, lo=-360.0, hi=360.0),
                  sha256=sha256_file(full))
    else:
        raise k.error("type", f"{json.dumps(sky_type)} is not one of \"constant\", \"gradient\", \"envmap\"")
    k.finish()

    points = []
    for p in t.array_of_tables("point_lights"):
        p.expect("position", "power", "color")
        points.append(PointLight(
            position=p.vec3("position", kind="position"),
            power=p.number("power", lo=0.0, hi=MAX_POWER),
            color=p.vec3("color", [1.0, 1.0, 1.0], kind="color"),
        ))
        p.finish()

    spots = []
    for p in t.array_of_tables("spot_lights"):
        p.expect("position", "direction", "color", "power", "outer_angle", "inner_angle")
        position = p.vec3("position", kind="position")
        direction = p.vec3("direction", kind="direction")
        color = p.vec3("color", [1.0, 1.0, 1.0], kind="color")
        power = p.number("power", lo=0.0, hi=MAX_POWER)
        outer = p.number("outer_angle", lo=0.0, hi=90.0, lo_open=True)
        inner = p.number("inner_angle", outer, lo=0.0)
        if inner > outer:
            raise p.error("inner_angle", f"{_fmt(inner)} must not exceed outer_angle = {_fmt(outer)}")
        p.finish()
        spots.append(SpotLight(position, direction, power, outer, inner, color))

    t.finish()
    return Lighting(
        name=tod,
        path=path.absolute(),
        sky=sky,
        sun=sun,
        point_lights=tuple(points),
        spot_lights=tuple(spots),
        sha256=sha256_file(path),
    )


def _check_envmap(path: Path, err) -> None:
    """The sky map must open as an image (header only)."""
    try:
        import OpenImageIO as oiio
    except ImportError:  # pragma: no cover - OIIO is a dependency
        return
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        msg = oiio.geterror().strip().splitlines()
        raise err(f"cannot be read as an image ({msg[0] if msg else 'unknown format'})")
    try:
        spec = inp.spec()
        if spec.width < 1 or spec.height < 1:
            raise err("has no pixels")
    finally:
        inp.close()
