"""Constants, the layout grid and the materials shared by every example zone."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from bakefarm.estimators import FINAL_SAMPLES  # noqa: F401  (re-exported: the example zones' final samples)

LEVELS = [1, 3, 6, 10, 16, 25, 40, 70, 120]
RESOLUTION = 512
PREVIEW_SAMPLES = 16
TIMES_OF_DAY = ("dawn", "noon", "night")

#: Where the Delft CityJSON lives when no source is given (override: $BAKEFARM_DELFT_SOURCE):
#: the shared scenes folder beside the repository (<repo>/../shared).
DEFAULT_DELFT_SOURCE = Path(__file__).resolve().parents[4] / "shared" / "scenes" / "delft" / "delft.json"

# Named in every file written (zone.toml header, glTF asset.generator): kept as it was when the
# examples lived in the core package, so the example zones stay byte-identical.
_GENERATOR = "bakefarm.examples"
_Q = 0.125  # layout grid (exactly representable in float32)
_GROUND_MARGIN = 64.0  # metres of ground plane beyond the zone bounds
_BURY = -1.0  # solids start this far below the ground plane


def _q(x: float) -> float:
    """Snap to the 1/8 m layout grid (exact in float32)."""
    return round(float(x) / _Q) * _Q


# =========================================================================== materials


@dataclass(frozen=True)
class Material:
    name: str
    albedo: tuple[float, float, float]
    emissive: tuple[float, float, float] | None = None  # emissiveFactor, each in [0, 1]
    strength: float = 1.0  # KHR_materials_emissive_strength

    @property
    def radiance(self) -> tuple[float, float, float]:
        """Emitted radiance in W/(m^2 sr)."""
        if self.emissive is None:
            return (0.0, 0.0, 0.0)
        return tuple(c * self.strength for c in self.emissive)  # type: ignore[return-value]


def _mat(name, albedo, emissive=None, strength=1.0) -> Material:
    return Material(name, tuple(albedo), None if emissive is None else tuple(emissive), strength)


MATERIALS = {
    m.name: m
    for m in [
        # ground
        _mat("asphalt", (0.20, 0.20, 0.21)),
        _mat("pavement", (0.42, 0.40, 0.37)),
        _mat("water", (0.20, 0.23, 0.26)),
        # buildings
        _mat("concrete", (0.55, 0.54, 0.50)),
        _mat("brick", (0.45, 0.28, 0.22)),
        _mat("plaster", (0.66, 0.61, 0.52)),
        _mat("glass", (0.30, 0.35, 0.40)),
        _mat("stone", (0.50, 0.47, 0.42)),
        _mat("roof_metal", (0.48, 0.49, 0.51)),
        _mat("steel_red", (0.55, 0.24, 0.20)),
        _mat("steel_blue", (0.22, 0.33, 0.52)),
        _mat("crane_yellow", (0.62, 0.48, 0.20)),
        # emissive signs: radiance = emissiveFactor * strength, 5..50 W/(m^2 sr)
        _mat("sign_pink", (0.5, 0.5, 0.5), (1.0, 0.18, 0.55), 30.0),
        _mat("sign_cyan", (0.5, 0.5, 0.5), (0.15, 0.85, 1.0), 25.0),
        _mat("sign_amber", (0.5, 0.5, 0.5), (1.0, 0.55, 0.12), 20.0),
        _mat("sign_white", (0.5, 0.5, 0.5), (1.0, 0.95, 0.85), 12.0),
        _mat("sign_green", (0.5, 0.5, 0.5), (0.30, 1.0, 0.40), 15.0),
        # delft
        _mat("delft_building", (0.45, 0.32, 0.26)),
        _mat("delft_road", (0.22, 0.22, 0.23)),
        _mat("delft_landuse", (0.36, 0.33, 0.28)),
        _mat("delft_plantcover", (0.22, 0.32, 0.20)),
        _mat("delft_water", (0.20, 0.23, 0.26)),
        _mat("delft_wall", (0.42, 0.40, 0.36)),
        _mat("delft_bridge", (0.40, 0.40, 0.40)),
        _mat("delft_ground", (0.25, 0.25, 0.22)),
    ]
}
SIGN_MATERIALS = ("sign_pink", "sign_cyan", "sign_amber", "sign_white", "sign_green")
