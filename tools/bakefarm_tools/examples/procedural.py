"""The three procedural zones (harbour, oldtown, downtown), each fully determined by its seed."""

from __future__ import annotations

from collections.abc import Callable

from .city import City
from .common import _BURY, SIGN_MATERIALS, _q

# ---------------------------------------------------------------------------- zones


def _height_sampler(rng, kind):
    """Callables drawing building heights (metres)."""
    if kind == "oldtown":
        return [lambda: rng.uniform(8.0, 14.0), lambda: rng.uniform(10.0, 20.0)]
    if kind == "harbour":
        return [lambda: rng.uniform(8.0, 14.0), lambda: rng.uniform(12.0, 24.0), lambda: rng.uniform(28.0, 60.0)]
    if kind == "downtown":
        return [lambda: rng.uniform(18.0, 45.0), lambda: rng.uniform(30.0, 70.0),
                lambda: rng.uniform(45.0, 90.0), lambda: rng.uniform(70.0, 115.0)]
    raise ValueError(kind)


def _assign(city: City, required: list[tuple[str, Callable]]) -> dict[int, str]:
    """Pick a distinct block for each required feature (first block that fits, random order)."""
    order = [int(i) for i in city.rng.permutation(len(city.blocks))]
    taken: dict[int, str] = {}
    for feature, fits in required:
        for i in order:
            if i not in taken and fits(city.blocks[i]):
                taken[i] = feature
                break
        else:
            raise RuntimeError(f"{city.name}: no block fits feature {feature!r}")
    return taken


def _dims(blk):
    return blk[1] - blk[0], blk[3] - blk[2]


def _gen_oldtown() -> City:
    c = City("oldtown", seed=1101, size_x=256.0, size_z=256.0)
    c.street_grid(block_x=(34.0, 56.0), block_z=(30.0, 48.0), street_w=(7.0, 11.0))
    hs = _height_sampler(c.rng, "oldtown")
    mats = ["brick", "plaster", "stone"]
    need = [
        ("courtyard", lambda b: min(_dims(b)) >= 34),
        ("gate", lambda b: _dims(b)[0] >= 22 and _dims(b)[1] <= 48),
        ("alley", lambda b: _dims(b)[1] >= 24),
        ("plaza", lambda b: min(_dims(b)) >= 26),
        ("church", lambda b: min(_dims(b)) >= 28),
    ]
    special = _assign(c, need)
    for i, blk in enumerate(c.blocks):
        kind = special.get(i)
        if kind == "courtyard":
            c.fill_courtyard(blk, c.uni(12.0, 18.0), "plaster")
        elif kind == "gate":
            c.fill_gate(blk, c.uni(12.0, 16.0), "stone")
        elif kind == "alley":
            c.fill_alley(blk, hs, mats)
        elif kind == "plaza":
            c.fill_plaza(blk)
        elif kind == "church":
            bx0, bx1, bz0, bz1 = blk
            cz = _q((bz0 + bz1) / 2)
            nave = c.box("stone", bx0 + 3, bx1 - 3, _BURY, 18.0, cz - 7, cz + 7)
            c.facade_faces(nave, _q(bx0 + 3), _q(bx1 - 3), cz - 7, cz + 7, 18.0, sides="z")
            # bell tower on the nave's west end, tall slender spire on top
            tx = _q(bx0 + 4)
            c.box("stone", tx, tx + 8, 18.0, 42.0, cz - 4, cz + 4)
            c.box("roof_metal", tx + 2, tx + 6, 42.0, 58.0, cz - 2, cz + 2)
            c._count("church")
        else:
            c.fill_rows(blk, hs, mats)
    c.footbridge(deck_y=6.0)
    c.add_signs(16)
    c.add_street_lights(spacing=28.0, height=5.5)
    return c


def _gen_harbour() -> City:
    c = City("harbour", seed=2203, size_x=384.0, size_z=320.0)
    _, z0, _, z1 = c.bounds
    c.water_z = _q(z1 - 100.0)  # the southern 100 m is the harbour basin
    c.extra_ground_lines = [c.water_z]
    c.street_grid(block_x=(50.0, 80.0), block_z=(36.0, 60.0), street_w=(10.0, 18.0), z_hi=c.water_z - 14.0)
    hs = _height_sampler(c.rng, "harbour")
    mats = ["concrete", "brick", "glass"]
    need = [
        ("courtyard", lambda b: min(_dims(b)) >= 36),
        ("gate", lambda b: _dims(b)[0] >= 24 and _dims(b)[1] <= 60),
        ("alley", lambda b: _dims(b)[1] >= 24),
        ("towers", lambda b: True),
        ("towers", lambda b: True),
    ]
    special = _assign(c, need)
    for i, blk in enumerate(c.blocks):
        kind = special.get(i)
        bx0, bx1, bz0, bz1 = blk
        if kind == "courtyard":
            c.fill_courtyard(blk, c.uni(14.0, 20.0), "brick")
        elif kind == "gate":
            c.fill_gate(blk, c.uni(14.0, 20.0), "concrete", passage_w=7.0, passage_h=5.5)
        elif kind == "alley":
            c.fill_alley(blk, [hs[0], hs[1]], ["brick", "concrete"])
        elif kind == "towers":
            c.fill_towers(blk, [hs[2]], mats, tiers=(1, 2))
        elif bz1 > c.water_z - 80:  # quay side: warehouses and container stacks
            wz1 = _q(bz0 + (bz1 - bz0) * c.rng.uniform(0.45, 0.6))
            host = c.box("roof_metal" if c.rng.random() < 0.5 else "concrete",
                         bx0, bx1, _BURY, c.uni(9.0, 14.0), bz0, wz1)
            c.facade_faces(host, bx0, bx1, bz0, wz1, 9.0, sides="z")
            c._count("warehouse")
            z = _q(wz1 + 4.0)
            while z + 2.5 <= bz1:
                x = _q(bx0 + 1.0)
                while x + 12.25 <= bx1:
                    k = int(c.rng.integers(1, 5))
                    if c.rng.random() < 0.8:
                        c.box("steel_red" if c.rng.random() < 0.5 else "steel_blue",
                              x, x + 12.25, _BURY, 2.625 * k, z, z + 2.5)
                    x = _q(x + 12.75)
                z = _q(z + 3.0)
            c._count("container_yard")
        else:
            c.fill_rows(blk, [hs[0], hs[1]], ["brick", "concrete"])
    # quay edge: piers, cranes and a ship on the water
    x0, _, x1, _ = c.bounds
    for k in range(3):
        px = _q(x0 + (k + 0.5) * (x1 - x0) / 3 + c.rng.uniform(-20, 20))
        c.box("concrete", px - 5, px + 5, _BURY, 1.5, c.water_z - 2.0, c.water_z + 60.0)
        c._count("pier")
        # gantry crane on the pier: four legs, machine house, boom over the water
        cz0, cz1 = _q(c.water_z + 8.0), _q(c.water_z + 20.0)
        for lx in (px - 4.0, px + 3.0):
            for lz in (cz0, cz1 - 1.0):
                c.box("crane_yellow", lx, lx + 1.0, 1.5, 36.0, lz, lz + 1.0)
        c.box("crane_yellow", px - 4.5, px + 4.5, 36.0, 40.0, cz0 - 0.5, cz1 + 0.5)
        c.box("crane_yellow", px - 1.0, px + 1.0, 40.0, 41.5, cz0 - 12.0, cz1 + 30.0)
        c._count("crane")
    sx = _q(x0 + (x1 - x0) * 0.5)
    c.box("steel_blue", sx + 20, sx + 100, _BURY, 6.0, c.water_z + 70, c.water_z + 86)
    c.box("plaster", sx + 80, sx + 94, 6.0, 16.0, c.water_z + 72, c.water_z + 84)
    c._count("ship")
    c.footbridge(deck_y=6.5)
    c.add_signs(14, big=True)
    c.add_street_lights(spacing=36.0, height=7.0)
    # a few lights on the piers at night
    for k in range(3):
        c.spots.append({"position": [_q(x0 + (k + 0.5) * (x1 - x0) / 3), 12.0, _q(c.water_z + 40.0)],
                        "direction": [0.0, -1.0, 0.3], "color": [1.0, 0.85, 0.6], "power": 600.0,
                        "outer_angle": 50.0, "inner_angle": 30.0})
    return c


def _gen_downtown() -> City:
    c = City("downtown", seed=3307, size_x=512.0, size_z=512.0)
    c.street_grid(block_x=(54.0, 90.0), block_z=(50.0, 80.0), street_w=(14.0, 26.0))
    hs = _height_sampler(c.rng, "downtown")
    mats = ["glass", "concrete", "stone", "plaster"]
    need = [
        ("landmark", lambda b: min(_dims(b)) >= 50),
        ("courtyard", lambda b: min(_dims(b)) >= 40),
        ("gate", lambda b: _dims(b)[0] >= 30 and _dims(b)[1] <= 80),
        ("alley", lambda b: _dims(b)[1] >= 30),
        ("plaza", lambda b: min(_dims(b)) >= 30),
    ]
    special = _assign(c, need)
    for i, blk in enumerate(c.blocks):
        kind = special.get(i)
        bx0, bx1, bz0, bz1 = blk
        if kind == "landmark":
            cx, cz = (bx0 + bx1) / 2, (bz0 + bz1) / 2
            c.tower(_q(cx - 20), _q(cx + 20), _q(cz - 20), _q(cz + 20), 118.0, ["glass", "concrete"], tiers=3)
        elif kind == "courtyard":
            c.fill_courtyard(blk, c.uni(20.0, 32.0), "stone")
        elif kind == "gate":
            c.fill_gate(blk, c.uni(20.0, 35.0), "concrete", passage_w=8.0, passage_h=6.0)
        elif kind == "alley":
            c.fill_alley(blk, [hs[0], hs[1]], ["brick", "plaster", "concrete"])
        elif kind == "plaza":
            c.fill_plaza(blk)
        else:
            c.fill_towers(blk, hs, mats)
    # rooftop billboards along the roof edge of a few towers
    roofs = [i for i, o in enumerate(c.occ) if o[4] > 20 and (o[3] - o[0]) > 14 and (o[5] - o[2]) > 14]
    placed = 0
    for k in c.rng.permutation(len(roofs)):
        if placed >= 6:
            break
        host = roofs[int(k)]
        x0, y0, z0, x1, y1, z1 = c.occ[host]
        w = c.uni(8.0, min(14.0, x1 - x0 - 3))
        bx = c.uni(x0 + 1.0, x1 - 1.0 - w)
        bz = _q(z0 + 1.5) if c.rng.random() < 0.5 else _q(z1 - 2.0)
        aabb = (bx, y1, bz, bx + w, y1 + 4.0, bz + 0.5)
        if not c.free(aabb, 0.3, ignore=[host]):
            continue
        c.box(c.pick(SIGN_MATERIALS), bx, bx + w, y1, y1 + 4.0, bz, bz + 0.5, table=c.signs)
        c._count("billboard")
        placed += 1
    c.footbridge(deck_y=7.0)
    c.add_signs(24, big=True)
    c.add_street_lights(spacing=40.0, height=8.0, max_points=16, max_spots=8)
    return c


PROCEDURAL_ZONES = {
    "harbour": (_gen_harbour, "Procedural harbour: quay blocks, warehouses, container stacks, "
                              "piers with cranes, a ship, a basin (water ground), towers up to 60 m."),
    "oldtown": (_gen_oldtown, "Procedural old town: narrow streets, terraced houses, a church "
                              "with a 58 m spire, a plaza with a market-hall roof."),
    "downtown": (_gen_downtown, "Procedural downtown: wide streets, towers 20-118 m with setbacks, "
                                "rooftop billboards."),
}
_COMMON = ("Every zone has streets, a courtyard building, a narrow through-alley, an underpass "
           "(gate building), a footbridge and emissive signs.")
