"""Names, file types and the bounds every zone and lighting value must stay within (docs/asset-format.md, "Limits")."""

from __future__ import annotations

import re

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
