"""``lighting/<tod>.toml``: list and load a zone's times of day."""

from __future__ import annotations

import json
from pathlib import Path

from .fields import AssetError, _Fields, _fmt, _read_toml, _resolve_inside, validate_name
from .hashing import sha256_file
from .limits import MAX_POWER, MAX_RADIANCE, MAX_SUN_RADIUS, SKY_EXTENSIONS
from .model import Lighting, PointLight, Sky, SpotLight, Sun, Zone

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
