"""The loaded zone and lighting: frozen dataclasses and their job-document blocks (docs/job-format.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..estimators import FINAL_SAMPLES
from .fields import _display
from .hashing import content_hash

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
class FinalSettings:
    """A zone's own adaptive settings for the final quality ([quality.final]); None: the default
    of bakefarm.estimators."""

    target_rel_error: float | None = None          # level 0's target; the levels above by the default rule
    level_targets: tuple[float, ...] | None = None  # or one target a level
    min_samples: int | None = None                 # the first check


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
    quality: tuple[tuple[str, int], ...] = (("preview", 16), ("final", FINAL_SAMPLES))
    final: FinalSettings = field(default_factory=FinalSettings)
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
