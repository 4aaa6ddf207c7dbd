"""``[quality.*]`` of zone.toml: samples per quality, and the final quality's adaptive settings
(bakefarm.estimators has the defaults and why)."""

from __future__ import annotations

from .fields import AssetError, _check_number, _describe, _Fields
from .limits import MAX_SAMPLES, QUALITIES
from .model import FinalSettings, Zone

#: what [quality.final] may set besides samples
FINAL_KEYS = ("target_rel_error", "min_samples")


def parse_quality(t: _Fields) -> tuple[dict[str, int], FinalSettings]:
    """Samples per quality and the final quality's own settings. A per-level target list is
    checked against the level count by :func:`check_final_levels` once the levels are known."""
    quality = dict(Zone.__dataclass_fields__["quality"].default)
    final = FinalSettings()
    q = t.sub("quality", required=False)
    if q is None:
        return quality, final
    q.expect(*QUALITIES)
    for qname in QUALITIES:
        sub = q.sub(qname, required=False)
        if sub is None:
            continue
        if qname != "final":
            for key in FINAL_KEYS:
                if sub.has(key):
                    raise sub.error(key, "adaptive sampling is the final quality's: set it in [quality.final]")
        sub.expect("samples", *(FINAL_KEYS if qname == "final" else ()))
        quality[qname] = sub.integer("samples", quality[qname], lo=1, hi=MAX_SAMPLES)
        if qname == "final":
            final = _final(sub, quality[qname])
        sub.finish()
    q.finish()
    return quality, final


def _final(sub: _Fields, samples: int) -> FinalSettings:
    target, per_level = None, None
    if sub.has("target_rel_error"):
        raw = sub.raw("target_rel_error")
        if isinstance(raw, list):
            if not raw:
                raise sub.error("target_rel_error", "is empty: give one target a level, or one number for level 0")
            per_level = tuple(
                _check_number(x, lambda why, i=i: AssetError(sub.path, f"{sub.name('target_rel_error')}[{i}]", why),
                              0.0, 1.0, lo_open=True)
                for i, x in enumerate(raw))
        elif isinstance(raw, (int, float)) and not isinstance(raw, bool):
            target = sub.number("target_rel_error", lo=0.0, hi=1.0, lo_open=True)
        else:
            raise sub.error("target_rel_error", f"expected a number in (0, 1] (level 0's target) or an array of "
                                                f"them (one a level), got {_describe(raw)}")
    min_samples = None
    if sub.has("min_samples"):
        min_samples = sub.integer("min_samples", lo=1, hi=MAX_SAMPLES)
        if min_samples > samples:
            raise sub.error("min_samples", f"{min_samples} is more than samples = {samples} (the most a texel takes)")
    return FinalSettings(target, per_level, min_samples)


def check_final_levels(t: _Fields, final: FinalSettings, n_levels: int) -> None:
    if final.level_targets is not None and len(final.level_targets) != n_levels:
        raise AssetError(t.path, "quality.final.target_rel_error",
                         f"has {len(final.level_targets)} targets for {n_levels} levels (one a level, "
                         "or one number for level 0)")
