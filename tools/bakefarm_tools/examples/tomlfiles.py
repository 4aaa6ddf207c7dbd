"""zone.toml and lighting/<tod>.toml of an example zone, written byte for byte the same every run."""

from __future__ import annotations

import json
import json.encoder
import math
from pathlib import Path

import numpy as np

from .common import _GENERATOR, FINAL_SAMPLES, LEVELS, PREVIEW_SAMPLES, RESOLUTION, TIMES_OF_DAY
from .meshes import _write_bytes

# =========================================================================== TOML output


def _tv(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if not math.isfinite(f):
            raise ValueError("non-finite value in TOML")
        f = round(f, 6) + 0.0  # tidy, and no "-0.0"
        return repr(f)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_tv(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _toml(header: str, top: dict, tables: list[tuple[str, dict]], arrays: list[tuple[str, list[dict]]] = ()) -> str:
    lines = [f"# {line}".rstrip() for line in header.strip().splitlines()]
    if top:
        lines.append("")
    for k, v in top.items():
        lines.append(f"{k} = {_tv(v)}")
    for name, t in tables:
        lines.append("")
        lines.append(f"[{name}]")
        for k, v in t.items():
            lines.append(f"{k} = {_tv(v)}")
    for name, items in arrays:
        for t in items:
            lines.append("")
            lines.append(f"[[{name}]]")
            for k, v in t.items():
                lines.append(f"{k} = {_tv(v)}")
    return "\n".join(lines) + "\n"


def _zone_toml(name: str, description: str, bounds, geometry: list[str], datum=None) -> str:
    x0, z0, x1, z1 = bounds
    tables = [("bounds", {"x0": float(x0), "z0": float(z0), "x1": float(x1), "z1": float(z1)})]
    if datum is not None:
        tables.append(("datum", datum))
    tables += [
        ("bake", {"seed": 1}),
        ("quality.preview", {"samples": PREVIEW_SAMPLES}),
        ("quality.final", {"samples": FINAL_SAMPLES}),
    ]
    top = {"resolution": RESOLUTION, "levels": LEVELS, "geometry": geometry}
    return _toml(f'Example zone "{name}" written by {_GENERATOR}.\n{description}', top, tables)


def _lighting_toml(zone: str, tod: str, points: list[dict], spots: list[dict]) -> str:
    """dawn / noon / night lighting; local lights only at night."""
    if tod == "dawn":
        header = "Dawn: low warm sun in the east-north-east, warm gradient sky."
        tables = [
            ("sun", {"azimuth": 78.0, "elevation": 8.0, "irradiance": 350.0,
                     "color": [1.0, 0.62, 0.36], "angular_radius": 0.27}),
            ("sky", {"type": "gradient", "zenith": [3.5, 4.6, 7.8],
                     "horizon": [9.0, 6.6, 4.4], "ground": [1.4, 1.2, 1.0]}),
        ]
        return _toml(f"{zone}: {header}", {}, tables)
    if tod == "noon":
        header = "Noon: high sun in the south, blue gradient sky (about 80 W/m^2 diffuse)."
        tables = [
            ("sun", {"azimuth": 180.0, "elevation": 60.0, "irradiance": 950.0,
                     "color": [1.0, 0.97, 0.92], "angular_radius": 0.27}),
            ("sky", {"type": "gradient", "zenith": [14.0, 22.0, 40.0],
                     "horizon": [30.0, 34.0, 38.0], "ground": [16.0, 15.0, 13.0]}),
        ]
        return _toml(f"{zone}: {header}", {}, tables)
    if tod == "night":
        header = ("Night: no sun, dark sky with orange sky glow at the horizon; street lamps\n"
                  "(point lights) and spot lights near signs and streets.")
        tables = [("sky", {"type": "gradient", "zenith": [0.0005, 0.0007, 0.0015],
                           "horizon": [0.004, 0.003, 0.002], "ground": [0.0005, 0.0005, 0.0005]})]
        arrays = [("point_lights", points), ("spot_lights", spots)]
        return _toml(f"{zone}: {header}", {}, tables, arrays)
    raise ValueError(tod)


def _write_lighting(zdir: Path, zone: str, points: list[dict], spots: list[dict]) -> None:
    for tod in TIMES_OF_DAY:
        _write_bytes(zdir / "lighting" / f"{tod}.toml",
                     _lighting_toml(zone, tod, points, spots).encode("utf-8"))
