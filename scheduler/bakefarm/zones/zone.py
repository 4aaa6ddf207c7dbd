"""``zone.toml``: load and validate a zone folder (load_zone)."""

from __future__ import annotations

import os
from pathlib import Path

from .fields import (
    AssetError,
    _check_number,
    _describe,
    _display,
    _display_base,
    _Fields,
    _fmt,
    _read_toml,
    validate_name,
)
from .geometry import _zone_geometry
from .hashing import sha256_file
from .limits import (
    MAX_BOUNCES,
    MAX_COORD,
    MAX_EXTENT,
    MAX_JOBS_PER_BAKE,
    MAX_RESOLUTION,
    MIN_RESOLUTION,
    MIN_TILE_SIZE,
    QUALITIES,
)
from .model import BakeSettings, Bounds, Datum, Zone
from .quality import check_final_levels, parse_quality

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
            raise t.error("resolution",
                          f"expected an integer (a power of two) or \"auto\", got {_describe(t.table['resolution'])}")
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

    quality, final = parse_quality(t)

    geometry = _zone_geometry(t, root, shown, base)
    t.finish()

    if resolution_auto:
        from ..placement import auto_resolution

        resolution = auto_resolution((x0, z0, x1, z1))
        max_levels = resolution.bit_length()
        if level_count is not None and level_count > max_levels:
            raise t.error("level_count", f"{level_count} is more than the {max_levels} levels of the "
                                         f"{resolution}x{resolution} mip chain resolution = \"auto\" chose")
    if levels_auto:
        from ..placement import DEFAULT_LEVEL_COUNT, auto_levels_cached

        n = level_count if level_count is not None else min(DEFAULT_LEVEL_COUNT, max_levels)
        try:
            levels = list(auto_levels_cached(tuple((g.path, g.sha256) for g in geometry),
                                             (x0, z0, x1, z1), resolution, n))
        except AssetError as e:  # placement names the absolute path: show it as every other error
            raise AssetError(_display(Path(e.path), base), e.field, e.why) from None
        # the same bounds as written heights: absurd geometry heights (1e38 m) gave equal levels
        if not all(abs(h) <= MAX_EXTENT for h in levels) or any(
                b <= a for a, b in zip(levels, levels[1:], strict=False)):
            raise t.error("levels", f'"auto" placed {", ".join(_fmt(h) for h in levels)} from the geometry: '
                                    f"levels must increase and lie within +-{_fmt(MAX_EXTENT)} m "
                                    "(are the geometry's heights in metres?)")

    check_final_levels(t, final, len(levels))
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
        final=final,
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
