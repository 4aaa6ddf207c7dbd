"""The one inputs key of a bake: what the farm dedupes on, and what the watcher records.

A bake's **inputs key** (:func:`inputs_key`) is a sha256 over a canonical JSON document of
everything its baked bytes depend on and nothing else (:func:`product_inputs`):

=====================================================================  ==========  ===  ======
input                                                                  irradiance  ao   height
=====================================================================  ==========  ===  ======
geometry files and what they reference (content), the ``geometry`` list  yes       yes  yes
``resolution``, ``bounds``, ``bake.seed``, ``bake.min_valid_fraction``,  yes       yes  yes
``datum``, samples of the quality (or the override), baker version
``levels``                                                               yes       yes  --
``bake.max_bounces``, ``bake.include_direct``                            yes       --   --
``bake.ao_radius``                                                       --        yes  --
the lighting file and its sky map (content)                              yes       --   --
``bake.tile_size``, other qualities' samples, comments, formatting       --        --   --
any other ``[bake]`` setting (until it is classified here)               yes       yes  yes
the planned jobs' ``settings`` (estimators by quality and lighting)      yes       yes  yes
=====================================================================  ==========  ===  ======

Values are the validated, defaulted ones, so writing out a default changes nothing; tiling
never changes a bit, so ``tile_size`` affects nothing.  The same function keys a bake
submitted through the API (``bakefarm submit``) and one the watcher submits for a commit
(:mod:`bakefarm.vcs.changes`), so the two dedupe against each other: a submit of what the
watcher already baked is a cache hit, and the other way round.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any

from ..zones import Lighting, Zone, content_hash

__all__ = ["INPUTS_SCHEMA", "BAKE_ONLY_FOR", "BAKE_AFFECTS_NOTHING", "product_inputs", "inputs_hash",
           "inputs_key", "default_baker_version"]

INPUTS_SCHEMA = "bakefarm.inputs/1"
#: [bake] settings that only some products depend on (all others: every product)
BAKE_ONLY_FOR: dict[str, set[str]] = {"ao_radius": {"ao"}, "max_bounces": {"irradiance"},
                                      "include_direct": {"irradiance"}}
#: [bake] settings that change no bit of any product (tiling is invisible in the results)
BAKE_AFFECTS_NOTHING = {"tile_size"}


def default_baker_version() -> str:
    """The baker version in every key unless configured otherwise: the package version (the
    C++ baker and the scheduler are released together)."""
    from .. import __version__

    return __version__


def product_inputs(zone: Zone, lighting: Lighting | None, product: str, *, quality: str,
                   samples: int | None, baker: str) -> dict[str, Any]:
    """The canonical document the inputs key is taken over (see the module table)."""
    b = zone.bake
    geo_files = []
    for g in zone.geometry:
        geo_files.append(g.path)
        geo_files.extend(g.deps)
    settings: dict[str, Any] = {
        "resolution": zone.resolution,
        "bounds": zone.bounds.to_job(),
        "datum": None if zone.datum is None else {"crs": zone.datum.crs, "origin": list(zone.datum.origin)},
    }
    if product != "height":
        settings["levels"] = [float(h) for h in zone.levels]
    # [bake]: every setting counts for every product unless classified here, so a setting added
    # to BakeSettings later re-bakes too much rather than too little
    for f in dataclasses.fields(b):
        if f.name in BAKE_AFFECTS_NOTHING:
            continue
        only = BAKE_ONLY_FOR.get(f.name)
        if only is None or product in only:
            v = getattr(b, f.name)
            settings[f.name] = list(v) if isinstance(v, tuple) else v
    # what the planned jobs tell the baker beyond the zone (estimators chosen by quality and
    # lighting, bakefarm.estimators), minus what this product does not read
    from ..plan import plan_jobs

    job = plan_jobs(zone, lighting if product == "irradiance" else None, (product,), quality, samples=samples)[0]
    # the planned job's count, not the quality's: at final each product takes its own
    # (bakefarm.estimators.product_samples), and a change of those must change the key
    settings["samples"] = int(job["samples"])
    job_settings = {k: v for k, v in sorted(job.get("settings", {}).items())
                    if k not in BAKE_AFFECTS_NOTHING and (k not in BAKE_ONLY_FOR or product in BAKE_ONLY_FOR[k])}
    doc: dict[str, Any] = {
        "schema": INPUTS_SCHEMA,
        "zone": zone.name,
        "product": product,
        "tod": lighting.name if product == "irradiance" and lighting is not None else None,
        "quality": quality,
        "baker_version": baker,
        "settings": settings,
        "geometry": content_hash(geo_files, root=zone.root) if geo_files else None,
        "geometry_files": [g.rel for g in zone.geometry],
        "job_settings": job_settings,
    }
    if product == "irradiance":
        if lighting is None:
            raise ValueError("irradiance needs a lighting file")
        doc["lighting"] = content_hash(lighting.input_files(), root=zone.root)
    return doc


def inputs_hash(doc: dict) -> str:
    """The key of a :func:`product_inputs` document."""
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def inputs_key(zone: Zone, lighting: Lighting | None, product: str, *, quality: str, samples: int | None,
               baker: str | None = None) -> str:
    """The inputs key of one product of a validated zone (``baker``: default the package version)."""
    return inputs_hash(product_inputs(zone, lighting, product, quality=quality, samples=samples,
                                      baker=baker or default_baker_version()))
