"""atheris harness: a lighting file through ``bakefarm.zones.load_lighting``.

Property: load_lighting returns a Lighting whose job block has finite numbers, or raises
AssetError naming the lighting file, never another exception. The zone folder has a real sky map
(lighting/sky.hdr) so ``type = "envmap"`` opens an image.

    .venv/bin/python fuzz/fuzz_lighting_toml.py fuzz/corpus/lighting_toml -dict=fuzz/dict/toml.dict
"""

from __future__ import annotations

import json
import math
import sys

sys.path.insert(0, __import__("os").path.dirname(__file__))
import fixture  # noqa: E402

_zone = None


def check(data: bytes) -> None:
    global _zone
    from bakefarm import zones

    if _zone is None:
        _zone = zones.load_zone(fixture.scratch_zone())
    (_zone.root / "lighting" / "fz.toml").write_bytes(data)
    try:
        lighting = zones.load_lighting(_zone, "fz")
    except zones.AssetError as e:
        assert e.path.startswith("zones/fz/lighting"), e.path
        return
    # The job block goes to the worker as JSON: every number in it must be finite.
    job = lighting.to_job()
    text = json.dumps(job, allow_nan=False)
    assert all(math.isfinite(x) for x in _numbers(json.loads(text))), text


def _numbers(v):
    if isinstance(v, dict):
        for x in v.values():
            yield from _numbers(x)
    elif isinstance(v, list):
        for x in v:
            yield from _numbers(x)
    elif isinstance(v, (int, float)) and not isinstance(v, bool):
        yield v


if __name__ == "__main__":
    fixture.main(check, ["bakefarm.zones", "tomllib"])
