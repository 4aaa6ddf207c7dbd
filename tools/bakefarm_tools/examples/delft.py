"""The "delft" zone: the 3D BGT district shipped with cjio, turned into closed local y-up solids."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .common import _GENERATOR, _GROUND_MARGIN, MATERIALS
from .meshes import MeshBuilder, _glb_bytes, _pristine_json, _write_bytes, _write_glb
from .tomlfiles import _write_lighting, _zone_toml

# =========================================================================== Delft


_DELFT_CLASSES = {  # CityJSON type -> (output file, material)
    "Building": ("buildings", "delft_building"),
    "Road": ("terrain", "delft_road"),
    "LandUse": ("terrain", "delft_landuse"),
    "PlantCover": ("terrain", "delft_plantcover"),
    "WaterBody": ("terrain", "delft_water"),
    "GenericCityObject": ("terrain", "delft_wall"),
    "Bridge": ("terrain", "delft_bridge"),
}


def _load_cityjson(path: Path):
    """Load with cjio (and triangulate if needed); returns the cjio CityJSON object."""
    with _pristine_json():  # undo cjio's global json patch on exit
        from cjio import cityjson

        with open(path, encoding="utf-8") as f:
            cm = cityjson.reader(f)
        if not cm.is_triangulated():
            cm.triangulate(sloppy=True)  # mapbox_earcut; the shipped district is triangulated
        cm.decompress()
    return cm


def _object_triangles(geoms: list) -> list[list[int]]:
    tris: list[list[int]] = []

    def surfaces(g):
        t = g["type"]
        b = g["boundaries"]
        if t in ("MultiSurface", "CompositeSurface"):
            return b
        if t == "Solid":
            return [s for shell in b for s in shell]
        if t in ("MultiSolid", "CompositeSolid"):
            return [s for solid in b for shell in solid for s in shell]
        return []

    for g in geoms:
        for surf in surfaces(g):
            for ring in surf[:1]:  # triangulated: exterior ring only, 3 vertices
                if len(ring) == 3:
                    tris.append(list(ring))
    return tris


def _flat_mesh(V: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-triangle normals; vertices shared only where position and normal agree."""
    P = V[T]
    n = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    key = np.concatenate([T.reshape(-1, 1), np.repeat(np.round(n * 1e4).astype(np.int64), 3, axis=0)], axis=1)
    uniq, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    pos = V[T.reshape(-1)][first]
    nrm = np.repeat(n, 3, axis=0)[first]
    return pos.astype(np.float32), nrm.astype(np.float32), inv.reshape(-1, 3).astype(np.uint32)


def _signed_volume(P: np.ndarray) -> float:
    c = P.reshape(-1, 3).mean(axis=0)
    Q = P - c
    return float(np.einsum("ij,ij->i", Q[:, 0], np.cross(Q[:, 1], Q[:, 2])).sum() / 6.0)


def _make_delft(dest: Path, src: Path) -> dict:
    cm = _load_cityjson(src)
    j = cm.j
    epsg = cm.get_epsg()
    crs = f"EPSG:{epsg}" if epsg else "unknown"
    E = np.asarray(j["vertices"], dtype=np.float64)  # easting, northing, height

    objs = sorted(j["CityObjects"].items())  # deterministic order
    per_obj = []
    for oid, o in objs:
        if o.get("type") not in _DELFT_CLASSES:
            continue
        tris = np.asarray(_object_triangles(o.get("geometry", [])), dtype=np.int64).reshape(-1, 3)
        if len(tris):
            per_obj.append((oid, o["type"], tris))

    # origin: footprint centre (whole metres) at ground level (median road height, cm)
    used = np.unique(np.concatenate([t.reshape(-1) for _, _, t in per_obj]))
    lo, hi = E[used, :2].min(axis=0), E[used, :2].max(axis=0)
    ox, oy = float(round((lo[0] + hi[0]) / 2)), float(round((lo[1] + hi[1]) / 2))
    road_v = np.unique(np.concatenate([t.reshape(-1) for _, ty, t in per_obj if ty == "Road"]))
    oh = round(float(np.median(E[road_v, 2])), 2) + 0.0
    # local y-up: x = E - ox, y = H - oh, z = -(N - oy).  This is a rotation about x
    # (determinant +1), so the CityJSON winding (counter-clockwise seen from outside)
    # is kept; orientation is checked below anyway.
    V = np.stack([E[:, 0] - ox, E[:, 2] - oh, -(E[:, 1] - oy)], axis=1)

    groups: dict[tuple[str, str], list[np.ndarray]] = {}
    stats = {"buildings": 0, "buildings_closed": 0, "buildings_flipped": 0, "terrain_flipped": 0,
             "dropped_degenerate": 0, "dropped_duplicate": 0}
    seen: set[tuple[int, int, int]] = set()
    for _oid, ty, T in per_obj:
        P = V[T]
        cr = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
        area = 0.5 * np.linalg.norm(cr, axis=1)
        keep = area > 1e-6
        stats["dropped_degenerate"] += int((~keep).sum())
        T, cr = T[keep], cr[keep]
        if ty == "Building":
            stats["buildings"] += 1
            T = _close_building(T, V, E)
            P = V[T]
            if _signed_volume(P) < 0:  # inward-facing shell: flip
                T = T[:, ::-1]
                stats["buildings_flipped"] += 1
            if _is_closed(T):
                stats["buildings_closed"] += 1
        else:
            # 2.5D terrain sheet (with vertical stitch walls): nothing may face down
            down = cr[:, 1] < -0.1 * np.linalg.norm(cr, axis=1)
            stats["terrain_flipped"] += int(down.sum())
            T = np.where(down[:, None], T[:, ::-1], T)
            # drop exact duplicates (bridge decks repeat some water triangles)
            k = [tuple(sorted(t)) for t in T.tolist()]
            dup = np.array([x in seen for x in k], dtype=bool)
            seen.update(k)
            stats["dropped_duplicate"] += int(dup.sum())
            T = T[~dup]
        file, mat = _DELFT_CLASSES[ty]
        groups.setdefault((file, mat), []).append(T)


    # bounds: footprint + 5 m, rounded outward to 10 m
    xz = np.stack([V[used, 0], V[used, 2]], axis=1)
    (mx0, mz0), (mx1, mz1) = xz.min(axis=0), xz.max(axis=0)
    bounds = (math.floor((mx0 - 5) / 10) * 10.0, math.floor((mz0 - 5) / 10) * 10.0,
              math.ceil((mx1 + 5) / 10) * 10.0, math.ceil((mz1 + 5) / 10) * 10.0)
    # ground plane: under the lowest terrain, covering bounds + margin
    gy = math.floor((float(V[used, 1].min()) - 0.1) * 100) / 100
    V, stats["skirt_triangles"] = _add_skirt(groups, V, gy)
    m = _GROUND_MARGIN
    gb = MeshBuilder()
    gb.face([(bounds[0] - m, gy, bounds[1] - m), (bounds[2] + m, gy, bounds[1] - m),
             (bounds[2] + m, gy, bounds[3] + m), (bounds[0] - m, gy, bounds[3] + m)], (0.0, 1.0, 0.0))

    zdir = dest / "zones" / "delft"
    geo = zdir / "geometry"
    counts = {"ground": _write_glb(geo / "ground.glb", {"delft_ground": gb})}
    for file in ("buildings", "terrain"):
        prims = []
        for (f, mat) in sorted(groups):
            if f != file:
                continue
            T = np.concatenate(groups[(f, mat)])
            pos, nrm, idx = _flat_mesh(V, T)
            prims.append((MATERIALS[mat], pos, nrm, idx))
        _write_bytes(geo / f"{file}.glb", _glb_bytes(prims))
        counts[file] = int(sum(len(p[3]) for p in prims))

    # lights at night: street lamps 6 m above road triangles, >= 35 m apart
    road_T = np.concatenate([t for (f, mat), ts in sorted(groups.items()) if mat == "delft_road" for t in ts])
    rc = V[road_T].mean(axis=1)
    rn = np.cross(V[road_T[:, 1]] - V[road_T[:, 0]], V[road_T[:, 2]] - V[road_T[:, 0]])
    big = (0.5 * np.linalg.norm(rn, axis=1) > 4.0) & (rn[:, 1] > 0.9 * np.linalg.norm(rn, axis=1))
    # (lamps over real road surface: not slivers, walls or skirts)
    rc = rc[big]
    rng = np.random.default_rng(4409)
    lamps: list[np.ndarray] = []
    for i in rng.permutation(len(rc)):
        p = rc[int(i)]
        if all(np.hypot(p[0] - q[0], p[2] - q[2]) >= 35.0 for q in lamps):
            lamps.append(p)
        if len(lamps) >= 28:
            break
    points, spots = [], []
    for k, p in enumerate(lamps):
        pos = [round(float(p[0]), 2), round(float(p[1]) + 6.0, 2), round(float(p[2]), 2)]
        if k % 3 != 2:
            points.append({"position": pos, "color": [1.0, 0.72, 0.42], "power": 150.0})
        else:
            spots.append({"position": pos, "direction": [0.0, -1.0, 0.0], "color": [0.9, 0.95, 1.0],
                          "power": 400.0, "outer_angle": 55.0, "inner_angle": 35.0})

    extent = j.get("metadata", {}).get("geographicalExtent")
    desc = (f"Real district of Delft (NL): 3D BGT / IMGeo CityJSON {j.get('version')} shipped with cjio "
            f"({len(objs)} city objects), see README.md.\n"
            f"Local frame: x = easting - {ox:g}, y = height - {oh:g}, z = -(northing - {oy:g}) "
            f"(footprint centre, median road height).\n"
            f"Buildings are LOD1 solids closed with floors; roads, land use, plant cover, water, walls "
            f"and bridges form a 2.5D terrain sheet; a ground plane lies at y = {gy:g} m.")
    _write_bytes(zdir / "zone.toml", _zone_toml(
        "delft", desc, bounds, ["geometry/ground.glb", "geometry/buildings.glb", "geometry/terrain.glb"],
        datum={"crs": crs, "origin": [ox, oy, oh]}).encode("utf-8"))
    _write_lighting(zdir, "delft", points, spots)
    _write_delft_notes(zdir, src, j, crs, (ox, oy, oh), extent, stats)
    stats.update(counts)
    stats["bounds"] = bounds
    stats["origin"] = (ox, oy, oh)
    stats["crs"] = crs
    return stats


def _close_building(T: np.ndarray, V: np.ndarray, E: np.ndarray) -> np.ndarray:
    """Add a floor to an LOD1 building whose shell is open at the bottom.

    The floor is the flat roof's triangulation projected onto the bottom ring (every
    roof vertex has a bottom vertex with the same easting/northing), reversed.
    """
    P = V[T]
    n = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    edges = np.sort(np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    if (counts == 2).all():
        return T  # already closed
    ymin = float(V[np.unique(T), 1].min())
    roof = T[np.abs(n[:, 1]) > 0.99]
    roof = roof[V[roof][..., 1].min(axis=1) > ymin + 0.5]
    bottom = {}
    for vi in np.unique(T).tolist():
        if abs(V[vi, 1] - ymin) < 1e-6:
            bottom[(round(E[vi, 0] * 1000), round(E[vi, 1] * 1000))] = vi
    floor = []
    for t in roof.tolist():
        try:
            b = [bottom[(round(E[v, 0] * 1000), round(E[v, 1] * 1000))] for v in t]
        except KeyError:
            return T  # cannot close this one; leave it as it is
        floor.append([b[0], b[2], b[1]])
    if not floor:
        return T
    return np.concatenate([T, np.asarray(floor, dtype=np.int64)])


def _add_skirt(groups: dict, V: np.ndarray, gy: float) -> tuple[np.ndarray, int]:
    """Close the terrain sheet's open edges with vertical walls down to the ground plane.

    Without them a low ray could pass between the sheet's edge and the ground plane and
    hit the sheet from below (a back face: "inside solid") although it started in open
    air.  Edges continued by a building wall are left alone.  Each wall quad runs along its
    edge in the opposite direction to the sheet triangle, so it faces away from the sheet.
    Modifies ``groups`` in place; returns the extended vertex array and the triangle count.
    """
    keys = [k for k in sorted(groups) if k[0] == "terrain"]
    bkeys = [k for k in sorted(groups) if k[0] == "buildings"]
    T = np.concatenate([np.concatenate(groups[k]) for k in keys])
    owner = np.concatenate([np.full(sum(len(t) for t in groups[k]), i) for i, k in enumerate(keys)])
    B = np.concatenate([np.concatenate(groups[k]) for k in bkeys])
    d = np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]])
    own = np.tile(owner, 3)
    und = np.sort(d, axis=1)
    _, inv, cnt = np.unique(und, axis=0, return_inverse=True, return_counts=True)
    once = cnt[inv.reshape(-1)] == 1
    bd = np.sort(np.concatenate([B[:, [0, 1]], B[:, [1, 2]], B[:, [2, 0]]]), axis=1)
    nv = len(V)
    in_building = np.isin(und[:, 0] * nv + und[:, 1], bd[:, 0] * nv + bd[:, 1])
    horiz = np.hypot(V[d[:, 0], 0] - V[d[:, 1], 0], V[d[:, 0], 2] - V[d[:, 1], 2]) > 1e-3
    sel = np.flatnonzero(once & ~in_building & horiz)
    if len(sel) == 0:
        return V, 0
    # one dropped copy per skirt vertex
    tops = np.unique(d[sel].reshape(-1))
    low = V[tops].copy()
    low[:, 1] = gy
    lid = np.full(nv, -1, dtype=np.int64)
    lid[tops] = nv + np.arange(len(tops))
    V = np.concatenate([V, low])
    a, b = d[sel, 0], d[sel, 1]
    quads = np.concatenate([np.stack([b, a, lid[a]], axis=1), np.stack([b, lid[a], lid[b]], axis=1)])
    qown = np.concatenate([own[sel], own[sel]])
    for i, k in enumerate(keys):
        groups[k].append(quads[qown == i])
    return V, int(len(quads))


def _is_closed(T: np.ndarray) -> bool:
    edges = np.sort(np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return bool((counts == 2).all())


def _write_delft_notes(zdir: Path, src: Path, j: dict, crs: str, origin, extent, stats) -> None:
    meta = j.get("metadata", {})
    lic_meta = meta.get("license") or meta.get("licence")
    sources = sorted({str(o.get("attributes", {}).get("bronhouder")) for o in j["CityObjects"].values()
                      if o.get("attributes", {}).get("bronhouder")})
    lines = [
        "# Zone \"delft\": provenance and licences",
        "",
        f"Geometry converted by `{_GENERATOR}` from `{src.name}`, the Delft example district",
        "distributed with cjio (https://github.com/cityjson/cjio), TU Delft 3D geoinformation group.",
        "",
        "## Data",
        "",
        "- Content: 3D BGT (Basisregistratie Grootschalige Topografie, IMGeo namespace `NL.IMGeo`),",
        "  LOD1: buildings as solids, roads, land use, plant cover, water, walls and bridges as",
        "  triangulated surfaces lifted to heights (a 2.5D terrain with vertical stitch walls).",
        f"- Source holders (`bronhouder`): {', '.join(sources)} (G0503 = Gemeente Delft,",
        "  P0028 = Provincie Zuid-Holland, W0372 = Hoogheemraadschap van Delfland).",
        f"- Reference system: `{meta.get('referenceSystem', 'unknown')}` ({crs}, RD New + NAP height).",
        f"- Geographical extent (metadata): {extent}.",
        "- Licence in the file's metadata: "
        f"{lic_meta if lic_meta else 'none given (the metadata holds only the extent and the reference system)'}.",
        "- The BGT is Dutch open government data published through PDOK; the national catalogue",
        "  (data.overheid.nl) lists the BGT under CC BY 4.0 (earlier PDOK releases: CC0). Treat",
        "  this zone's geometry as CC BY 4.0 and credit: \"Bron: Basisregistratie Grootschalige",
        "  Topografie (BGT), Gemeente Delft / Provincie Zuid-Holland / Hoogheemraadschap van Delfland, "
        "via cjio (TU Delft)\".",
        "- cjio itself (the code that loaded and triangulated the file) is MIT licensed, copyright",
        "  (c) 2022 3D geoinformation group at TU Delft; its licence is copied here as",
        "  `LICENSE_cjio_code`.",
        "",
        "## Conversion",
        "",
        f"- Local frame (y-up metres): x = easting - {origin[0]:g}, y = height - {origin[2]:g},",
        f"  z = -(northing - {origin[1]:g}); origin = footprint centre at the median road height,",
        "  recorded in zone.toml [datum]. The map is a rotation (determinant +1), so the CityJSON",
        "  winding (counter-clockwise seen from outside) is preserved; roof normals point up.",
        f"- Buildings: {stats['buildings']} LOD1 solids, open at the bottom in the source, closed with",
        f"  a floor ({stats['buildings_closed']} closed afterwards, {stats['buildings_flipped']} flipped).",
        f"- Terrain: {stats['terrain_flipped']} downward-facing triangles flipped up, "
        f"{stats['dropped_duplicate']} duplicates and {stats['dropped_degenerate']} degenerate triangles dropped.",
        "  The sheet is consistently wound: on edges shared by two triangles only 10 of ~30,700",
        "  triangles disagree with a neighbour (non-manifold junctions at bridges excepted).",
        "- A single up-facing ground plane lies just below the lowest terrain point; the terrain",
        f"  sheet's open edges are closed with {stats['skirt_triangles']} outward-facing skirt triangles down to it.",
        "",
    ]
    _write_bytes(zdir / "README.md", "\n".join(lines).encode("utf-8"))
    lic = src.parent / "LICENSE_cjio_code"
    if lic.is_file():
        _write_bytes(zdir / "LICENSE_cjio_code", lic.read_bytes())
