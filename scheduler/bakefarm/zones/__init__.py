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

The package, one concept a module: :mod:`.limits` (names, file types, bounds), :mod:`.fields`
(AssetError and the TOML table reader), :mod:`.model` (the dataclasses), :mod:`.hashing`,
:mod:`.geometry` (the geometry files a zone lists), :mod:`.zone` (``zone.toml``) and
:mod:`.lighting` (``lighting/<tod>.toml``).  Import from ``bakefarm.zones``.
"""

from __future__ import annotations

from .fields import AssetError, validate_name
from .hashing import content_hash, sha256_file
from .lighting import list_times_of_day, load_lighting
from .limits import (
                     GEOMETRY_EXTENSIONS,
                     MAX_BOUNCES,
                     MAX_COORD,
                     MAX_EXTENT,
                     MAX_JOBS_PER_BAKE,
                     MAX_POWER,
                     MAX_RADIANCE,
                     MAX_RESOLUTION,
                     MAX_SAMPLES,
                     MAX_SUN_RADIUS,
                     MIN_RESOLUTION,
                     MIN_TILE_SIZE,
                     NAME_RE,
                     QUALITIES,
                     SKY_EXTENSIONS,
)
from .model import (
                     BakeSettings,
                     Bounds,
                     Datum,
                     FinalSettings,
                     GeometryFile,
                     Lighting,
                     PointLight,
                     Sky,
                     SpotLight,
                     Sun,
                     Zone,
                     sun_direction,
)
from .zone import jobs_per_product, load_zone

__all__ = [
    "AssetError",
    "Bounds",
    "Datum",
    "BakeSettings",
    "FinalSettings",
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
    "MIN_RESOLUTION",
    "MAX_RESOLUTION",
    "MAX_EXTENT",
    "MAX_COORD",
    "MAX_SAMPLES",
    "MAX_BOUNCES",
    "MAX_SUN_RADIUS",
    "MAX_POWER",
    "MAX_RADIANCE",
]
