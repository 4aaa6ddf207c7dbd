"""Stability where methods fail: each case runs the real worker on a small generated scene and
returns a measured number with its pass bound (tests/test_stability.py asserts them; the accuracy
report lists them). Scenes are OBJ files written here; every output channel is checked for NaN/Inf.
"""

from __future__ import annotations

import json
import math
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bakefarm.slices import fill_invalid, read_exr

from .points import baker_points, job_for_files

__all__ = ["Result", "CASES", "run_all", "ObjWriter"]

BOX_FACES = [(0, 3, 2), (0, 2, 1), (4, 5, 6), (4, 6, 7), (0, 4, 7), (0, 7, 3),
             (1, 2, 6), (1, 6, 5), (0, 1, 5), (0, 5, 4), (3, 7, 6), (3, 6, 2)]


@dataclass
class Result:
    name: str
    what: str            # the measured quantity
    measured: float
    bound: str           # the pass condition, as text
    passed: bool
    details: dict = field(default_factory=dict)


class ObjWriter:
    """Triangles with materials (Kd albedo, Ke emission) into an OBJ + MTL pair."""

    def __init__(self):
        self.v: list[tuple] = []
        self.f: dict[str, list] = {}
        self.mtl: dict[str, tuple] = {}

    def material(self, name, albedo, emission=(0, 0, 0)):
        self.mtl[name] = (tuple(albedo), tuple(emission))
        return name

    def tri(self, mat, a, b, c):
        base = len(self.v)
        self.v += [tuple(a), tuple(b), tuple(c)]
        self.f.setdefault(mat, []).append((base, base + 1, base + 2))

    def box(self, mat, lo, hi, inward=False, flip=False):
        (x0, y0, z0), (x1, y1, z1) = lo, hi
        p = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
             (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
        for a, b, c in BOX_FACES:
            if inward != flip:
                b, c = c, b
            self.tri(mat, p[a], p[b], p[c])

    def quad_up(self, mat, x0, z0, x1, z1, y, down=False):
        a, b, c, d = (x0, y, z0), (x1, y, z0), (x1, y, z1), (x0, y, z1)
        if down:
            self.tri(mat, a, b, c)
            self.tri(mat, a, c, d)
        else:
            self.tri(mat, a, c, b)
            self.tri(mat, a, d, c)

    def write(self, path: Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        mtl = path.with_suffix(".mtl")
        mtl.write_text("".join(f"newmtl {n}\nKd {a[0]} {a[1]} {a[2]}\nKe {e[0]} {e[1]} {e[2]}\n"
                               for n, (a, e) in self.mtl.items()))
        lines = [f"mtllib {mtl.name}"] + [f"v {x!r} {y!r} {z!r}" for x, y, z in self.v]
        for m, faces in self.f.items():
            lines.append(f"usemtl {m}")
            lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
        path.write_text("\n".join(lines) + "\n")
        return path


def _bake(worker, job: dict, work: Path, tag: str, threads=None) -> dict:
    work.mkdir(parents=True, exist_ok=True)
    jp, out = work / f"{tag}.json", work / f"{tag}.exr"
    jp.write_text(json.dumps(job))
    cmd = [str(worker), "bake", "--job", str(jp), "--out", str(out)]
    if threads:
        cmd += ["--threads", str(threads)]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    ch, _attrs, _ = read_exr(out)
    t = {"valid": ch["valid"].astype(np.float64), "n": ch["n"].astype(np.float64)}
    if "R" in ch:
        t["value"] = np.stack([ch["R"], ch["G"], ch["B"]], axis=-1).astype(np.float64)
        t["var"] = np.stack([ch["var.R"], ch["var.G"], ch["var.B"]], axis=-1).astype(np.float64)
        if "se.R" in ch:
            t["se"] = np.stack([ch["se.R"], ch["se.G"], ch["se.B"]], axis=-1).astype(np.float64)
    else:
        t["value"] = ch["Y"][..., None].astype(np.float64)
    t["finite"] = all(np.isfinite(np.asarray(v)).all() for v in ch.values())
    return t


def _tile_job(obj, half, res, levels, level, samples, lighting, settings=None, tile=None, centre=(0.0, 0.0)):
    cx, cz = centre
    size = res >> level
    return job_for_files([obj] if obj else [], (cx - half, cz - half, cx + half, cz + half), lighting,
                         samples=samples, settings=settings, resolution=res, levels=levels, level=level,
                         tile=tile or {"x": 0, "y": 0, "width": size, "height": size}, name="stability")


BLACK = {"sky": {"type": "constant", "radiance": [0, 0, 0]}}


def walls_and_floors(worker, work: Path) -> Result:
    """A building cut by the slices: walls (0.3 m slabs) and a floor slab. Every surface has albedo
    0.5 and emission 0.5 and the sky has radiance 1, so L = 1 in all free space, indoors and out,
    and A = pi exactly everywhere: any texel (baked or filled) off pi is a dark (or bright) bleed."""
    w = ObjWriter()
    m = w.material("grey", (0.5, 0.5, 0.5), (0.5, 0.5, 0.5))
    w.quad_up(m, -40, -40, 40, 40, 0.0)
    walls = [((-6, -1, -6), (6, 6, -5.7)), ((-6, -1, 5.7), (6, 6, 6)), ((-6, -1, -5.7), (-5.7, 6, 5.7)),
             ((5.7, -1, -5.7), (6, 6, 5.7)), ((-5.7, 2.9, -5.7), (5.7, 3.1, 5.7)), ((-5.7, 5.8, -5.7), (5.7, 6, 5.7)),
             ((-0.15, -1, -5.7), (0.15, 2.9, 2.0))]
    for lo, hi in walls:
        w.box(m, lo, hi)
    obj = w.write(work / "walls.obj")
    worst, invalid, darkest = 0.0, 0, np.inf
    finite = True
    groups = {}
    for level in range(2):
        job = _tile_job(obj, 8.0, 64, [1.5, 3.0], level, 256, {"sky": {"type": "constant", "radiance": [1, 1, 1]}})
        t = _bake(worker, job, work, f"walls{level}")
        finite &= t["finite"]
        fill = fill_invalid(t["value"].astype(np.float32), t["valid"].astype(np.float32), 0.05)
        v = fill.values[..., 1] / math.pi
        invalid += int(fill.filled.sum())
        partial = ~fill.filled & (t["valid"] < 1)
        for name, mask in (("filled", fill.filled), ("partly_inside", partial), ("open", t["valid"] >= 1)):
            if mask.any():
                groups[f"L{level}_{name}"] = float(v[mask].mean())
                worst = max(worst, abs(float(v[mask].mean()) - 1))
        darkest = min(darkest, float(v.min()))
    bound = 0.01
    ok = worst < bound and darkest > 0.85 and invalid > 0 and finite
    return Result("walls_and_floors", "max |mean A/pi - 1| over filled, partly-inside and open texels",
                  worst, f"< {bound}; darkest texel > 0.85 pi (a black bleed halves it); texels filled > 0",
                  ok, {"filled_texels": invalid, "darkest_over_pi": darkest, **groups})


def thin_walls(worker, work: Path) -> Result:
    """A closed room of 0.1 m walls (six touching slabs) on a sunlit street. No light reaches
    inside, so the exact A in the room is 0: the leak is the room's mean A over the street's."""
    w = ObjWriter()
    g = w.material("ground", (0.3, 0.3, 0.3))
    wall = w.material("wall", (0.7, 0.7, 0.7))
    w.quad_up(g, -60, -60, 60, 60, 0.0)
    t_, lo, hi, top = 0.1, -3.0, 3.0, 3.0
    w.box(wall, (lo - t_, -1, lo - t_), (hi + t_, 0.0, hi + t_))          # floor (top at the street)
    w.box(wall, (lo - t_, top, lo - t_), (hi + t_, top + t_, hi + t_))    # roof
    w.box(wall, (lo - t_, 0.0, lo - t_), (hi + t_, top, lo))              # north
    w.box(wall, (lo - t_, 0.0, hi), (hi + t_, top, hi + t_))              # south
    w.box(wall, (lo - t_, 0.0, lo), (lo, top, hi))                        # west
    w.box(wall, (hi, 0.0, lo), (hi + t_, top, hi))                        # east
    obj = w.write(work / "thin.obj")
    el = math.radians(40)
    lighting = {"sun": {"direction": [0.0, math.sin(el), -math.cos(el)], "irradiance": [1000, 1000, 1000],
                        "angular_radius": 0.0047},
                "sky": {"type": "gradient", "zenith": [20, 30, 50], "horizon": [40, 40, 40], "ground": [10, 10, 10]}}
    job = _tile_job(obj, 8.0, 32, [1.5], 0, 256, lighting)  # 0.5 m texels
    t = _bake(worker, job, work, "thin")
    xs = -8.0 + (np.arange(32) + 0.5) * 0.5
    X, Z = np.meshgrid(xs, xs)
    inside = (np.abs(X) < hi - 0.5) & (np.abs(Z) < hi - 0.5)
    street = (np.abs(X) > hi + 1.0) | (np.abs(Z) > hi + 1.0)
    lum = t["value"] @ np.array([0.2126, 0.7152, 0.0722])
    leak = float(lum[inside].mean() / lum[street].mean())
    bound = 1e-4
    return Result("thin_walls", "room mean A / street mean A (exact: 0)", leak, f"< {bound:g}",
                  leak < bound and t["finite"],
                  {"room_texels": int(inside.sum()), "street_mean_A": float(lum[street].mean()),
                   "room_max_A": float(lum[inside].max())})


def _rect_solid_angle(x0, x1, z0, z1, h):
    def corner(a, b):
        s = np.sign(a) * np.sign(b)
        a, b = np.abs(a), np.abs(b)
        return s * np.arctan(a * b / (h * np.sqrt(h * h + a * a + b * b)))
    return corner(x1, z1) - corner(x0, z1) - corner(x1, z0) + corner(x0, z0)


def tiny_bright_light(worker, work: Path) -> Result:
    """An emissive 0.2 m square of radiance 1e5 W/(m^2 sr) 2 m above the slice, nothing else.
    Exact A = Le * Omega / 4 (rectangle solid angle), texel-averaged. The baker does not clamp.
    Found only by chance hits (sample_emitters off: fireflies), the slice mean must be unbiased and
    the texel errors the Bernoulli variance of a hit; with next-event estimation of the emitter (the
    default) the slice mean must be unbiased too and the texel errors those the baker states (se.*)."""
    w = ObjWriter()
    lamp = w.material("lamp", (0, 0, 0), (1e5, 1e5, 1e5))
    w.quad_up(lamp, -0.1, -0.1, 0.1, 0.1, 3.0, down=True)
    obj = w.write(work / "lamp.obj")
    half, res, samples = 4.0, 32, 1024
    sub = 8
    c = -half + (np.arange(res * sub) + 0.5) * (2 * half / (res * sub))
    X, Z = np.meshgrid(c, c)
    omega = _rect_solid_angle(-0.1 - X, 0.1 - X, -0.1 - Z, 0.1 - Z, 2.0)
    exact = (1e5 * omega / 4).reshape(res, sub, res, sub).mean(axis=(1, 3))

    chance = _bake(worker, _tile_job(obj, half, res, [1.0], 0, samples, BLACK, {"sample_emitters": False}),
                   work, "lamp_chance")
    est = chance["value"][..., 1]
    se = np.sqrt(chance["var"][..., 1] / np.maximum(chance["n"], 1))
    bias = float(est.sum() / exact.sum() - 1)
    bias_se = float(np.sqrt((se**2).sum()) / exact.sum())
    # Predicted texel error from the exact per-sample variance: A(p) = Le pi * Bernoulli(Omega / 4pi).
    p_hit = exact / (1e5 * math.pi)
    predicted = np.sqrt(((1e5 * math.pi) ** 2 * p_hit * (1 - p_hit) / samples).mean())
    ratio = float(np.sqrt(((est - exact) ** 2).mean()) / predicted)

    nee = _bake(worker, _tile_job(obj, half, res, [1.0], 0, samples, BLACK), work, "lamp_nee")
    est_nee, se_nee = nee["value"][..., 1], nee["se"][..., 1]
    bias_nee = float(est_nee.sum() / exact.sum() - 1)
    bias_nee_se = float(np.sqrt((se_nee**2).sum()) / exact.sum())
    rms_nee = float(np.sqrt(((est_nee - exact) ** 2).mean()))
    ratio_nee = rms_nee / float(np.sqrt((se_nee**2).mean()))
    ok = (abs(bias) < 4 * bias_se and 0.8 < ratio < 1.25 and chance["finite"]
          and abs(bias_nee) < 4 * bias_nee_se and 0.8 < ratio_nee < 1.25 and nee["finite"])
    return Result("tiny_bright_light", "slice-mean relative bias, chance hits (no clamping)", bias,
                  f"|bias| < 4 SE ({4 * bias_se:.3f}); texel RMS error / predicted in 0.8..1.25; the same"
                  " with emitter sampling against the stated error", ok,
                  {"bias_se": bias_se, "rms_over_predicted": ratio, "bias_nee": bias_nee,
                   "bias_nee_se": bias_nee_se, "rms_nee_over_stated": ratio_nee,
                   "rms_chance_over_nee": float(np.sqrt(((est - exact) ** 2).mean())) / rms_nee, "clamp": "none"})


def sun_1_degree(worker, work: Path) -> Result:
    """A sunlit 40 km plane, sun 1 degree above the horizon: A = rho E sin(el) / pi * Omega / 4."""
    w = ObjWriter()
    g = w.material("g", (0.6, 0.6, 0.6))
    half = 20000.0
    w.quad_up(g, -half, -half, half, half, 0.0)
    obj = w.write(work / "plane.obj")
    el = math.radians(1.0)
    lighting = {"sun": {"direction": [0.0, math.sin(el), -math.cos(el)], "irradiance": [1000, 1000, 1000],
                        "angular_radius": 0.0047}, "sky": BLACK["sky"]}
    levels = [1.0, 10.0, 120.0]
    worst = 0.0
    finite = True
    for level, h in enumerate(levels):
        job = _tile_job(obj, 32.0, 64, levels, level, 64, lighting, tile={"x": 0, "y": 0, "width": 16, "height": 16})
        t = _bake(worker, job, work, f"sun{level}")
        finite &= t["finite"]
        omega = _rect_solid_angle(-half, half, -half, half, h)
        exact = 0.6 * 1000 * math.sin(el) / math.pi * omega / 4
        worst = max(worst, abs(float(t["value"][..., 1].mean()) / exact - 1))
    return Result("sun_1_degree", "max relative error of the slice mean vs closed form", worst, "< 0.02",
                  worst < 0.02 and finite, {"closed_form_infinite": 0.6 * 1000 * math.sin(el) / 2})


def albedo_095(worker, work: Path) -> Result:
    """A closed room of albedo 0.95 emitting 1: A = pi / (1 - 0.95). With max_bounces B the path
    is truncated after B bounces: expected A = pi (1 - 0.95^(B+1)) / 0.05. Russian roulette alone
    (B = 1024) is unbiased."""
    w = ObjWriter()
    m = w.material("w", (0.95, 0.95, 0.95), (1, 1, 1))
    w.box(m, (-5, -5, -5), (5, 5, 5), inward=True)
    obj = w.write(work / "furnace.obj")
    exact = math.pi / 0.05
    out = {}
    for b in (8, 64, 1024):
        job = _tile_job(obj, 4.0, 8, [0.0], 0, 512, BLACK, settings={"max_bounces": b})
        t = _bake(worker, job, work, f"furnace{b}")
        mean = float(t["value"][..., 1].mean())
        se = float(np.sqrt((t["var"][..., 1] / t["n"]).sum()) / t["n"].size)
        out[b] = {"rel_error": mean / exact - 1, "expected": -(0.95 ** (b + 1)), "rel_se": se / exact,
                  "finite": t["finite"]}
    rr = out[1024]["rel_error"]
    ok = abs(rr) < 0.01 and all(abs(v["rel_error"] - v["expected"]) < 0.01 for v in out.values()) \
        and all(v["finite"] for v in out.values())
    return Result("albedo_095", "relative error with Russian roulette only (max_bounces 1024)", rr,
                  "< 0.01; truncated (8, 64 bounces) within 0.01 of -0.95^(B+1)", ok,
                  {f"bounces_{b}": v for b, v in out.items()})


def zone_4km(worker, work: Path) -> Result:
    """A 4 km zone with 1 m cubes at its centre and at its far corner (x, z = 1990 m). The same
    points around each cube (same sample streams) must give the same A: float precision far from
    the origin must not show. The cube's texel must be invalid and its neighbours valid."""
    w = ObjWriter()
    g = w.material("g", (0.4, 0.4, 0.4))
    cube = w.material("c", (0.7, 0.5, 0.3))
    w.quad_up(g, -4000, -4000, 4000, 4000, 0.0)  # the far cube is 2 km from the ground's edge too
    far = 1990.0
    for cx in (0.0, far):
        w.box(cube, (cx - 0.5, -0.5, cx - 0.5), (cx + 0.5, 1.0, cx + 0.5))
    obj = w.write(work / "big.obj")
    el = math.radians(35)
    lighting = {"sun": {"direction": [0.3, math.sin(el), -math.cos(el)], "irradiance": [900, 900, 900],
                        "angular_radius": 0.0},
                "sky": {"type": "gradient", "zenith": [20, 30, 50], "horizon": [40, 40, 40], "ground": [10, 10, 10]}}
    rng = np.random.default_rng(3)
    offs = (rng.uniform(-1.5, 1.5, (200, 3)) * [1, 0, 1]
            + np.column_stack([np.zeros(200), rng.uniform(0.05, 2.0, 200), np.zeros(200)]))
    job = job_for_files([obj], (-2000, -2000, 2000, 2000), lighting, resolution=4096, levels=[0.5])
    a = baker_points(worker, job, offs, 256, work, tag="centre")
    b = baker_points(worker, job, offs + [far, 0, far], 256, work, tag="corner")
    both = (a["valid"] > 0) & (b["valid"] > 0)
    la, lb = a["mean"][both, 1], b["mean"][both, 1]
    diff = float(np.abs(la - lb).max() / la.mean())
    # Level-0 texels are 0.98 m: the 9 x 9 texels around each cube at h = 0.5 m.
    size = 4096
    ring = np.ones((9, 9), dtype=bool)
    ring[3:6, 3:6] = False
    tiles = {}
    for name, c in (("centre", 0.0), ("corner", far)):
        ix = int((c + 2000) / 4000 * size)
        job_t = job_for_files([obj], (-2000, -2000, 2000, 2000), lighting, resolution=size, levels=[0.5],
                              samples=256, tile={"x": ix - 4, "y": ix - 4, "width": 9, "height": 9})
        tiles[name] = _bake(worker, job_t, work, f"big-{name}")
    ring_valid = {k: float(t["valid"][ring].mean()) for k, t in tiles.items()}
    # The invalid area (sum of 1 - valid times the texel area) is the cube's 1 m^2 cross-section.
    texel_area = (4000 / size) ** 2
    cube_area = {k: float((1 - t["valid"]).sum() * texel_area) for k, t in tiles.items()}
    ok = (diff < 0.01 and abs(ring_valid["centre"] - ring_valid["corner"]) < 0.01
          and all(abs(a - 1.0) < 0.1 for a in cube_area.values()) and all(t["finite"] for t in tiles.values()))
    return Result("zone_4km", "max |A(corner) - A(centre)| / mean A over 200 point pairs", diff,
                  "< 0.01; open-texel valid fraction equal at corner and centre (within 0.01); "
                  "invalid area = the cube's 1 m^2 within 10 % (sampling noise)", ok,
                  {"points": int(both.sum()), "ring_valid": ring_valid, "invalid_area_m2": cube_area})


def empty_zone(worker, work: Path) -> Result:
    """No geometry and a constant sky of radiance 2: A = 2 pi everywhere, AO = 1."""
    sky = {"sky": {"type": "constant", "radiance": [2, 2, 2]}}
    job = _tile_job(None, 8.0, 16, [1.0, 50.0], 0, 16, sky)
    t = _bake(worker, job, work, "empty")
    err_tile = float(np.abs(t["value"] / (2 * math.pi) - 1).max())  # half floats in the tile EXR
    p = baker_points(worker, job, [[0, 1, 0], [100, 5, -3]], 64, work, tag="empty")
    err_pts = float(np.abs(p["mean"] / (2 * math.pi) - 1).max())
    ao = dict(job, product="ao")
    a = _bake(worker, ao, work, "empty-ao")
    ok = err_pts < 1e-6 and err_tile < 1e-3 and float(a["value"].min()) == 1.0 and t["finite"] and a["finite"]
    return Result("empty_zone", "max |A / (2 pi) - 1| at points (float)", err_pts,
                  "< 1e-6 (tile EXR, half floats: < 1e-3; AO = 1)", ok,
                  {"tile_error": err_tile, "ao_min": float(a["value"].min())})


def all_back_faces(worker, work: Path) -> Result:
    """A street whose every triangle faces the wrong way (ground facing down, boxes inside out, as
    from an export with flipped normals): above the ground every sample whose line meets the
    ground sees its back face and is invalid; only near-horizontal lines that miss it stay valid
    (inside the inside-out boxes, lines meeting only their walls look like a room). No NaN/Inf,
    and no energy: paths end at back faces."""
    w = ObjWriter()
    m = w.material("m", (0.5, 0.5, 0.5))
    w.quad_up(m, -50, -50, 50, 50, 0.0, down=True)
    for x in (-6.0, 0.0, 6.0):
        w.box(m, (x - 2, -1, -2), (x + 2, 8, 2), flip=True)
    obj = w.write(work / "backfaces.obj")
    lighting = {"sun": {"direction": [0.0, 0.8, -0.6], "irradiance": [900, 900, 900]},
                "sky": {"type": "constant", "radiance": [1, 1, 1]}}
    job = _tile_job(obj, 16.0, 32, [1.0, 12.0], 0, 32, lighting)
    t = _bake(worker, job, work, "back")
    fill = fill_invalid(t["value"].astype(np.float32), t["valid"].astype(np.float32), 0.05)
    xs = -16.0 + (np.arange(32) + 0.5)
    X, Z = np.meshgrid(xs, xs)
    street = ~((np.abs(Z) < 2.5) & (np.abs(X) < 8.5))
    street_valid = float(t["valid"][street].mean())
    a_max = float(fill.values.max()) / math.pi  # paths end at back faces: never more than the sky
    ok = street_valid < 0.02 and a_max <= 1.0 + 1e-3 and t["finite"] and bool(np.isfinite(fill.values).all())
    return Result("all_back_faces", "valid fraction of street samples (only rays missing the ground)",
                  street_valid, "< 0.02; max A <= pi L_sky (no energy from back faces); all finite", ok,
                  {"max_A_over_pi_sky": a_max, "inside_boxes_valid": float(t["valid"][~street].mean()),
                   "filled_texels": int(fill.filled.sum())})


CASES = [walls_and_floors, thin_walls, tiny_bright_light, sun_1_degree, albedo_095, zone_4km,
         empty_zone, all_back_faces]


def run_all(worker, work: Path) -> list[Result]:
    return [case(worker, Path(work) / case.__name__) for case in CASES]
