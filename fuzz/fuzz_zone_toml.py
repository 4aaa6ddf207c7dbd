"""atheris harness: zone.toml through ``bakefarm.zones.load_zone`` (what ``bakefarm validate`` runs).

Property: load_zone returns a Zone or raises AssetError whose message names the zone's file, never
another exception. The zone folder holds a tiny GLB under each name the example zones list, so
``geometry`` entries, ``levels = "auto"`` (bakefarm.placement) and ``resolution = "auto"`` run for
real.

    .venv/bin/python fuzz/fuzz_zone_toml.py fuzz/corpus/zone_toml -dict=fuzz/dict/toml.dict
"""

from __future__ import annotations

import sys

sys.path.insert(0, __import__("os").path.dirname(__file__))
import fixture  # noqa: E402

_zone = None


def check(data: bytes) -> None:
    global _zone
    from bakefarm import zones

    if _zone is None:
        _zone = fixture.scratch_zone()
    (_zone / "zone.toml").write_bytes(data)
    try:
        z = zones.load_zone(_zone)
    except zones.AssetError as e:
        assert e.path.startswith("zones/fz"), e.path
        return
    # what the rest of the farm reads from a loaded zone must work too
    z.job_zone()
    for lvl in range(z.num_levels):
        z.level_size(lvl)
    assert z.levels == tuple(sorted(set(z.levels))), z.levels


if __name__ == "__main__":
    fixture.main(check, ["bakefarm.zones", "bakefarm.placement", "tomllib"])
