"""An open-shell agreement scene: the baker against Mitsuba where proxy meshes are not closed.

A courtyard of open-shell proxy meshes on a ground plane (outward normals, as proxy meshes have):

- ``tube``: a room without roof or floor, walls standing on the ground (its inside is reachable
  from the sky through the open top);
- ``roofless``: a room with walls and a floor (5 cm above the ground) but no roof;
- ``floorless``: a box with walls and a roof but no floor, standing on the ground (its inside is
  closed by the ground: unreachable);
- ``facade``: a lone facade plane facing the courtyard (its back is reachable free space);
- ``closed``: a closed box with a floor on the ground (touching solids; inside unreachable).

Two lightings (``CASES``): day, a delta sun and a constant sky; night, a dim sky and an emissive
panel over the tube (next-event estimation of emitters at p meets the validity rule). Points on a
grid at four heights, each labelled reachable (free space connected to the sky) from the
construction, not from either renderer.

What the reference computes (docs/results.md, "Open-shell agreement with Mitsuba (issue 13)"):
the physical A(p) at reachable points, Mitsuba with two-sided diffuse surfaces (a proxy's inside
faces reflect like its outside: a real wall has two sides) and every sample direction counted
(``physical``). Two more references match the baker's own conventions (two-sided surfaces, as the
baker shades a back face reached from free space with its normal flipped; samples dropped by the
baker's validity rule), so the baker's bias against the physical value is split into what its rule
does and what its implementation does: ``matched`` (w or -w, the baker's ``paired`` and
``two_sided``) and ``matched_w_only``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .compare import LUMA
from .points import baker_points, job_for_files

__all__ = [
    "SHELLS",
    "REFERENCES",
    "write_scene",
    "open_shell_job",
    "grid_points",
    "reachable",
    "relative_bias",
    "CASES",
    "scene_for",
    "MitsubaVariant",
]

GROUND_ALBEDO = 0.3
SHELL_ALBEDO = 0.6
FLOOR_GAP = 0.05
HALF = 20.0  # the zone is [-HALF, HALF]^2
HEIGHTS = (1.0, 2.5, 4.5, 7.5)

# name: (x0, x1, z0, z1, height, faces); faces from walls, roof, floor, or "facade" (one quad
# at z = z0 facing -z).
SHELLS = {
    "tube": (-14.0, -6.0, -14.0, -6.0, 5.0, ("walls",)),
    "roofless": (-3.0, 3.0, -15.0, -9.0, 4.0, ("walls", "floor")),
    "floorless": (6.0, 14.0, -14.0, -6.0, 6.0, ("walls", "roof")),
    "facade": (-8.0, 8.0, 8.0, 8.0, 8.0, ("facade",)),
    "closed": (10.0, 16.0, 3.0, 10.0, 10.0, ("walls", "roof", "floor")),
}

# Mitsuba references: (validity rule, two-sided BSDF, emitter sampling at p). The matched ones
# sample no emitter at p: with directions dropped Mitsuba's sampling at p is biased (mitsuba_ref),
# the ray's own hits are the consistent estimate of the mean over the kept directions (by day the
# baker samples nothing at p either; at night it samples the lamp, counting only directions its
# rule keeps, which is what the night case checks). The physical reference's difference from
# ``matched`` is the rule's share alone: the baker's surfaces reflect on both sides, as Mitsuba's.
REFERENCES = {
    "physical": ("none", True, True),
    "matched": ("two_sided", True, False),
    "matched_w_only": ("w_only", True, False),
}
MitsubaVariant = tuple[str, bool, bool]


def _quad(a, b, c, d, outward) -> list[list]:
    """Two triangles a-b-c, a-c-d, wound so that their normal points along ``outward``."""
    a, b, c, d = (np.asarray(v, dtype=float) for v in (a, b, c, d))
    n = np.cross(b - a, c - a)
    if np.dot(n, outward) < 0:
        b, d = d, b
    return [[a, b, c], [a, c, d]]


def _shell_quads(x0, x1, z0, z1, h, faces) -> list[list]:
    tris: list[list] = []
    if "facade" in faces:
        tris += _quad((x0, 0, z0), (x1, 0, z0), (x1, h, z0), (x0, h, z0), (0, 0, -1))
    if "walls" in faces:
        tris += _quad((x0, 0, z0), (x1, 0, z0), (x1, h, z0), (x0, h, z0), (0, 0, -1))
        tris += _quad((x0, 0, z1), (x1, 0, z1), (x1, h, z1), (x0, h, z1), (0, 0, 1))
        tris += _quad((x0, 0, z0), (x0, 0, z1), (x0, h, z1), (x0, h, z0), (-1, 0, 0))
        tris += _quad((x1, 0, z0), (x1, 0, z1), (x1, h, z1), (x1, h, z0), (1, 0, 0))
    if "roof" in faces:
        tris += _quad((x0, h, z0), (x1, h, z0), (x1, h, z1), (x0, h, z1), (0, 1, 0))
    if "floor" in faces:
        y = FLOOR_GAP if "roof" not in faces else 0.0
        tris += _quad((x0, y, z0), (x1, y, z0), (x1, y, z1), (x0, y, z1), (0, -1, 0))
    return tris


def write_scene(dest: Path | str, lamp: bool = False) -> Path:
    """The courtyard as an OBJ with its MTL (ground and shells as two materials; with ``lamp``, the
    night case's emissive panel); returns the OBJ."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    groups = {
        "ground": _quad((-100, 0, -100), (100, 0, -100), (100, 0, 100), (-100, 0, 100), (0, 1, 0)),
        "shell": [t for s in SHELLS.values() for t in _shell_quads(*s)],
    }
    mtl = f"newmtl ground\nKd {GROUND_ALBEDO} {GROUND_ALBEDO} {GROUND_ALBEDO}\n"
    mtl += f"newmtl shell\nKd {SHELL_ALBEDO} {SHELL_ALBEDO} {SHELL_ALBEDO}\n"
    if lamp:
        x0, x1, z0, z1, y = LAMP
        groups["lamp"] = _quad((x0, y, z0), (x1, y, z0), (x1, y, z1), (x0, y, z1), (0, -1, 0))
        mtl += f"newmtl lamp\nKd 0 0 0\nKe {LAMP_RADIANCE} {LAMP_RADIANCE} {LAMP_RADIANCE}\n"
    name = "open_shells_lamp" if lamp else "open_shells"
    (dest / f"{name}.mtl").write_text(mtl)
    lines = [f"mtllib {name}.mtl"]
    k = 0
    for group, tris in groups.items():
        lines.append(f"usemtl {group}")
        for tri in tris:
            lines += [f"v {v[0]:.6g} {v[1]:.6g} {v[2]:.6g}" for v in tri]
            lines.append(f"f {k + 1} {k + 2} {k + 3}")
            k += 3
    obj = dest / f"{name}.obj"
    obj.write_text("\n".join(lines) + "\n")
    return obj


# Day: a delta sun from the south-east and a constant sky (the baker samples neither at p).
# Night: a dim sky and an emissive panel facing down 4 m above the tube's open top, which the
# baker samples by next-event estimation at p and at every vertex (sample_emitters, the default).
LAMP = (-14.0, -6.0, -14.0, -6.0, 9.0)  # x0, x1, z0, z1, y
LAMP_RADIANCE = 5.0
CASES = {
    "day": {
        "sun": {"direction": [0.45, 0.75, 0.48], "irradiance": [3.0, 2.9, 2.7], "angular_radius": 0.0},
        "sky": {"type": "constant", "radiance": [0.35, 0.42, 0.55]},
    },
    "night": {"sky": {"type": "constant", "radiance": [0.02, 0.02, 0.03]}},
}


def scene_for(case: str, dest: Path | str) -> Path:
    return write_scene(Path(dest) / case, lamp=case == "night")


def open_shell_job(
    obj: Path,
    validity: str = "paired",
    max_backface_fraction: float = 1.0,
    case: str = "day",
    sample_emitters: bool = True,
) -> dict:
    settings = {
        "validity": validity,
        "max_backface_fraction": max_backface_fraction,
        "sample_emitters": sample_emitters,
    }
    lighting = json.loads(json.dumps(CASES[case]))
    if "sun" in lighting:
        n = np.asarray(lighting["sun"]["direction"], dtype=float)
        lighting["sun"]["direction"] = (n / np.linalg.norm(n)).tolist()
    return job_for_files(
        [obj], (-HALF, -HALF, HALF, HALF), lighting, settings=settings, name=f"open-shell-{case}-{validity}"
    )


def grid_points(step: float = 1.4, heights=HEIGHTS, clearance: float = 0.15) -> np.ndarray:
    """Grid points over the zone at ``heights``, none within ``clearance`` of a shell's face."""
    xs = np.arange(-HALF + 0.7, HALF, step)
    X, Y, Z = np.meshgrid(xs, np.asarray(heights, dtype=float), xs, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    return pts[_clear_of_faces(pts, clearance)]


def _clear_of_faces(p: np.ndarray, c: float) -> np.ndarray:
    ok = np.ones(len(p), dtype=bool)
    x, y, z = p.T
    for x0, x1, z0, z1, h, faces in SHELLS.values():
        in_x, in_z, in_y = (x > x0 - c) & (x < x1 + c), (z > z0 - c) & (z < z1 + c), y < h + c
        for zw in [z0] if "facade" in faces else [z0, z1] if "walls" in faces else []:
            ok &= ~(in_x & in_y & (np.abs(z - zw) < c))
        if "walls" in faces:
            for xw in (x0, x1):
                ok &= ~(in_z & in_y & (np.abs(x - xw) < c))
        for yh in ([h] if "roof" in faces else []) + ([FLOOR_GAP] if "floor" in faces else []):
            ok &= ~(in_x & in_z & (np.abs(y - yh) < c))
    return ok


def reachable(p: np.ndarray) -> np.ndarray:
    """Free space connected to the sky: everywhere but inside a shell with a roof (those stand on
    the ground, so their inside is closed) and below a raised floor."""
    ok = np.ones(len(p), dtype=bool)
    x, y, z = np.asarray(p, dtype=float).T
    for x0, x1, z0, z1, h, faces in SHELLS.values():
        inside = (x > x0) & (x < x1) & (z > z0) & (z < z1) & (y < h)
        if "roof" in faces:
            ok &= ~inside
        elif "floor" in faces:
            ok &= ~(inside & (y < FLOOR_GAP))
    return ok


def shell_of(p: np.ndarray) -> np.ndarray:
    """Which shell's footprint each point is over ('' outside all): for per-shell figures."""
    out = np.full(len(p), "", dtype=object)
    x, _, z = np.asarray(p, dtype=float).T
    for name, (x0, x1, z0, z1, _h, faces) in SHELLS.items():
        if "facade" in faces:
            continue
        out[(x > x0) & (x < x1) & (z > z0) & (z < z1)] = name
    return out


def relative_bias(a: dict, b: dict, mask) -> dict:
    """Mean over the masked points of the relative difference of luminance d = (a - b) / b and its
    standard error from both estimates' noise, sqrt(sum (se_a^2 + se_b^2) / b^2) / n; also the
    ratio of sums sum(a - b) / sum(b) and its standard error, rms z and the 95th percentile of |d|.
    The points are fixed: the standard error is that of the noise, the question being whether the
    two estimate the same values at these points."""
    la, lb = np.asarray(a["mean"]) @ LUMA, np.asarray(b["mean"]) @ LUMA
    sa, sb = np.asarray(a["stderr"]) @ LUMA, np.asarray(b["stderr"]) @ LUMA
    m = np.asarray(mask, dtype=bool) & (lb > 0)
    n = int(m.sum())
    if n == 0:
        return {"points": 0, "bias": 0.0, "bias_se": 0.0, "ratio_bias": 0.0, "ratio_bias_se": 0.0, "rms_z": 0.0}
    # Both renderers' noise; the floor is float32 rounding (the baker writes float32), for points
    # whose kept directions all see the same constant sky (zero variance in both).
    var = sa[m] ** 2 + sb[m] ** 2 + (1e-6 * lb[m]) ** 2
    d = (la[m] - lb[m]) / lb[m]
    total = lb[m].sum()
    return {
        "points": n,
        "bias": float(d.mean()),
        "bias_se": float(np.sqrt((var / lb[m] ** 2).sum()) / n),
        "ratio_bias": float((la[m] - lb[m]).sum() / total),
        "ratio_bias_se": float(np.sqrt(var.sum()) / total),
        "rms_z": float(np.sqrt(((la[m] - lb[m]) ** 2 / var).mean())),
        "p95_abs_rel": float(np.percentile(np.abs(d), 95)),
    }


def bake_points(
    worker,
    obj: Path,
    points: np.ndarray,
    work: Path,
    samples: int,
    rule: tuple,
    case: str = "day",
    threads: int | None = None,
) -> dict:
    """The baker at the points under one ``rule``: (validity, texel rule, sample_emitters)."""
    validity, fraction, emitters = rule
    job = open_shell_job(obj, validity, fraction, case, emitters)
    tag = f"{case}-{validity}-{fraction:g}-{int(emitters)}"
    return baker_points(worker, job, points, samples, work, threads=threads, tag=tag)


def mitsuba_points(
    obj: Path, points: np.ndarray, work: Path, spp: int, variant: MitsubaVariant, case: str = "day", seed: int = 7
) -> dict:
    from .mitsuba_ref import MitsubaReference

    validity, two_sided_bsdf, at_point = variant
    ref = MitsubaReference(
        open_shell_job(obj, case=case),
        work / f"mitsuba-{case}-{validity}-{int(two_sided_bsdf)}-{int(at_point)}",
        validity=validity,
        two_sided_bsdf=two_sided_bsdf,
        emitters_at_point=at_point,
    )
    return ref.estimate(points, spp, seed=seed)
