"""A job's scene and lighting as a Mitsuba 3 scene, and A(p) estimated with Mitsuba.

A(p) = (1/4) * integral over the sphere of L_in(p, w) dw = pi * E_w[L_in(p, w)] for uniform w:
a batch of rays from the points in uniform directions goes through Mitsuba's ``path``
integrator, and pi times their mean radiance is the estimate. Conventions matched to the baker
(docs/architecture.md):

- The primary ray starts in free space, so Mitsuba's integrator does no next-event estimation at p:
  a delta sun (``directional``) and point/spot lights are never seen directly, which is the bake's
  default (direct sun and local lights at p excluded). Sky and emissive surfaces seen directly
  count, as in the bake; Mitsuba's own emitter sampling at p (``Scene.sample_emitter_direction``,
  delta emitters dropped) is combined with the primary ray's own hits of emitters by multiple
  importance sampling (power heuristic, the uniform direction's density 1 / 4 pi), as the baker
  does with its own, independent emitter sampling. Chance hits alone of a small bright emitter or
  an envmap's sun from p make the estimate and its standard error heavy-tailed (most points never
  see them). ``include_direct`` jobs add E_sun/4 and I/d^2/4 per visible light by shadow rays.
- Samples whose nearest surface along w or -w is a back face are invalid and left out, as in the
  baker. Mitsuba's ``diffuse`` BSDF and ``area`` emitters are one-sided, so a path reaching a back
  face ends dark, as in the baker. For open shells, ``validity`` picks the rule (``"two_sided"``,
  the default above; ``"w_only"``: only w's nearest surface counts; ``"none"``: every sample
  counts) and ``two_sided_bsdf`` wraps every diffuse BSDF in Mitsuba's ``twosided`` (a back face
  reflects like its front): both off-default together are the physical irradiance at a reachable
  point of an open-shell scene (:mod:`bakefarm_tools.reference.open_shell`).
- ``max_depth = max_bounces + 1`` (Mitsuba counts segments); Russian roulette in both is unbiased.
- Materials: mean albedo (clamped to 0.999) and emission per material, from
  :mod:`bakefarm_tools.reference.geometry`. The sun's angular radius is not modelled (a delta sun):
  compare with ``angular_radius = 0`` for an exact match. Spot lights use Mitsuba's falloff
  (linear in angle between beam width and cutoff) where the baker uses a smoothstep in cosine:
  give them ``cos_inner == cos_outer`` (a hard edge) for an exact match.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from .geometry import load_geometry

__all__ = ["mitsuba_available", "MitsubaReference", "gradient_envmap", "VALIDITY_RULES"]

# Which samples the reference leaves out: w or -w meets a back face first (the baker's paired and
# two_sided rules), only w (the baker's w_only), none (the physical estimate at reachable points).
VALIDITY_RULES = ("two_sided", "w_only", "none")

_VARIANT = None


# Dr.Jit's LLVM backend needs a recent libLLVM (Debian 12's libllvm15 cannot select the
# intrinsics Dr.Jit 1.x emits); use Debian's libllvm19 when it is there.
_LIBLLVM = ("/usr/lib/x86_64-linux-gnu/libLLVM-19.so", "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1")


def _mi():
    global _VARIANT
    if "DRJIT_LIBLLVM_PATH" not in os.environ:
        for lib in _LIBLLVM:
            if os.path.exists(lib):
                os.environ["DRJIT_LIBLLVM_PATH"] = lib
                break
    import mitsuba as mi

    if _VARIANT is None:
        for v in ("llvm_ad_rgb", "scalar_rgb"):
            try:
                mi.set_variant(v)
                _VARIANT = v
                break
            except Exception:  # noqa: BLE001 - a variant whose backend (libLLVM) is missing
                continue
        if _VARIANT is None:
            raise RuntimeError("no usable Mitsuba variant (llvm_ad_rgb needs libLLVM)")
    return mi


def mitsuba_available() -> bool:
    try:
        _mi()
        return True
    except Exception:  # noqa: BLE001
        return False


def _write_ply(path: Path, triangles: np.ndarray, uv_period: float | None = None) -> None:
    """Unindexed binary PLY; with ``uv_period``, planar texture coordinates in metres / period
    (x, z on floors and roofs, x + z, y on walls)."""
    v = triangles.reshape(-1, 3).astype("<f4")
    n = len(triangles)
    faces = np.zeros(n, dtype=[("k", "u1"), ("i", "<i4", (3,))])
    faces["k"] = 3
    faces["i"] = np.arange(3 * n, dtype="<i4").reshape(n, 3)
    props = "property float x\nproperty float y\nproperty float z\n"
    data = v
    if uv_period:
        t = triangles
        nrm = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        flat = np.repeat(np.abs(nrm[:, 1]) > 0.5 * np.linalg.norm(nrm, axis=1), 3)
        p = v.astype(np.float64)
        u = np.where(flat, p[:, 0], p[:, 0] + p[:, 2]) / uv_period
        w = np.where(flat, p[:, 2], p[:, 1]) / uv_period
        data = np.column_stack([v, u.astype("<f4"), w.astype("<f4")]).astype("<f4")
        props += "property float u\nproperty float v\n"
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(v)}\n{props}"
              f"element face {n}\nproperty list uchar int vertex_indices\nend_header\n")
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(np.ascontiguousarray(data).tobytes())
        f.write(faces.tobytes())


def gradient_envmap(zenith, horizon, ground, height: int = 2048, width: int = 8) -> np.ndarray:
    """The baker's gradient sky as a lat-long image (row 0 at the zenith): ``ground`` below the
    horizon, ``horizon + (zenith - horizon) * y`` above it."""
    theta = (np.arange(height) + 0.5) / height * math.pi
    y = np.cos(theta)[:, None]
    z, h, g = (np.asarray(c, dtype=np.float64)[None, :] for c in (zenith, horizon, ground))
    rows = np.where(y < 0, g, h + (z - h) * np.clip(y, 0, 1))
    return np.repeat(rows[:, None, :], width, axis=1).astype(np.float32)


def _rgb(mi, c):
    return {"type": "rgb", "value": [float(x) for x in c]}


class MitsubaReference:
    """One job's scene in Mitsuba. ``job`` is a job document (docs/job-format.md) whose geometry
    paths are absolute; its ``settings.max_bounces`` and ``include_direct`` are honoured."""

    def __init__(self, job: dict, workdir: Path | str | None = None, checker: float | None = None,
                 validity: str = "two_sided", two_sided_bsdf: bool = False, emitters_at_point: bool = True):
        """``checker``: give every material a checkerboard of 0.5x and 1.5x its albedo with
        squares of this many metres (the same mean albedo), to measure what textures change.
        ``validity``: which samples are left out (module docstring); ``two_sided_bsdf``: back faces
        reflect (Mitsuba's ``twosided``) instead of ending the path dark. ``emitters_at_point``:
        Mitsuba's emitter sampling at p, MIS-combined with the uniform ray (off: the ray's own hits
        only). Where the rule drops directions that see an emitter (inside an open shell: the sky
        through a roof opening), that sampling is biased: it counts every visible emitter
        direction, while the uniform ray's term is the mean over the kept directions only."""
        if validity not in VALIDITY_RULES:
            raise ValueError(f"validity {validity!r}: expected one of {VALIDITY_RULES}")
        mi = _mi()
        self.validity = validity
        self.emitters_at_point = emitters_at_point
        self.mi = mi
        self.job = job
        settings = job.get("settings", {})
        self.max_bounces = int(settings.get("max_bounces", 64))
        self.include_direct = bool(settings.get("include_direct", False))
        self.skip_emissive = bool(settings.get("skip_emissive", False))
        self._tmp = tempfile.TemporaryDirectory(prefix="bakefarm-mitsuba-") if workdir is None else None
        work = Path(workdir or self._tmp.name)
        work.mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        groups = load_geometry([g["path"] for g in job["zone"]["geometry"]])
        scene: dict = {"type": "scene"}
        self.triangles = 0
        for i, g in enumerate(groups):
            ply = work / f"group{i}.ply"
            _write_ply(ply, g.triangles, uv_period=2 * checker if checker else None)
            reflectance = _rgb(mi, g.albedo)
            if checker:
                reflectance = {"type": "checkerboard",
                               "color0": _rgb(mi, [0.5 * c for c in g.albedo]),
                               "color1": _rgb(mi, [min(1.5 * c, 0.999) for c in g.albedo])}
            bsdf = {"type": "diffuse", "reflectance": reflectance}
            if two_sided_bsdf:
                bsdf = {"type": "twosided", "bsdf": bsdf}
            shape = {"type": "ply", "filename": str(ply), "face_normals": True, "bsdf": bsdf}
            if max(g.emission) > 0 and not self.skip_emissive:
                shape["emitter"] = {"type": "area", "radiance": _rgb(mi, g.emission)}
            scene[f"shape{i}"] = shape
            self.triangles += len(g.triangles)
        lighting = job["lighting"]
        self.lighting = lighting
        sun = lighting.get("sun")
        if sun and max(sun["irradiance"]) > 0:
            scene["sun"] = {"type": "directional", "direction": [-float(c) for c in sun["direction"]],
                            "irradiance": _rgb(mi, sun["irradiance"])}
        sky = lighting["sky"]
        if sky["type"] == "constant":
            if max(sky["radiance"]) > 0:
                scene["sky"] = {"type": "constant", "radiance": _rgb(mi, sky["radiance"])}
        elif sky["type"] == "gradient":
            img = gradient_envmap(sky["zenith"], sky["horizon"], sky["ground"])
            if img.max() > 0:
                scene["sky"] = {"type": "envmap", "bitmap": mi.Bitmap(img)}
        else:  # envmap: same lat-long convention (u = 0 at north, east at 1/4, row 0 at zenith)
            rot = math.degrees(float(sky.get("rotation", 0.0)))
            scene["sky"] = {"type": "envmap", "filename": str(sky["path"]), "scale": float(sky.get("scale", 1.0)),
                            "to_world": mi.ScalarTransform4f.rotate([0, 1, 0], -rot)}
        for i, p in enumerate(lighting.get("point_lights", [])):
            scene[f"point{i}"] = {"type": "point", "position": [float(c) for c in p["position"]],
                                  "intensity": _rgb(mi, p["intensity"])}
        for i, s in enumerate(lighting.get("spot_lights", [])):
            pos = np.array(s["position"], dtype=float)
            d = np.array(s["direction"], dtype=float)
            up = [0, 0, 1] if abs(d[1]) > 0.9 else [0, 1, 0]
            cutoff = math.degrees(math.acos(max(-1.0, min(1.0, s["cos_outer"]))))
            beam = math.degrees(math.acos(max(-1.0, min(1.0, s["cos_inner"]))))
            scene[f"spot{i}"] = {"type": "spot", "intensity": _rgb(mi, s["intensity"]),
                                 "cutoff_angle": cutoff, "beam_width": min(beam, cutoff * 0.9999),
                                 "to_world": mi.ScalarTransform4f.look_at(origin=pos.tolist(),
                                                                          target=(pos + d).tolist(), up=up)}
        # Mitsuba picks one emitter per next-event estimate in proportion to these weights
        # (default: uniformly); most of the light is the sun's and the sky's, so weight them up:
        # the sun gets half the picks, the sky a third, the rest share the remainder.
        others = [k for k in scene if k.startswith(("shape", "point", "spot"))
                  and (not k.startswith("shape") or "emitter" in scene[k])]
        if "sun" in scene:
            scene["sun"]["sampling_weight"] = 0.5 * max(1, len(others) + ("sky" in scene))
        if "sky" in scene:
            scene["sky"]["sampling_weight"] = 0.33 * max(1, len(others) + ("sun" in scene))
        self._emitters = [k for k in scene if k == "sky" or (k.startswith("shape") and "emitter" in scene[k])]
        self.scene = mi.load_dict(scene)
        self.integrator = mi.load_dict({"type": "path", "max_depth": self.max_bounces + 1,
                                        "hide_emitters": False})
        self.load_seconds = time.perf_counter() - start

    def _back_face(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        mi = self.mi
        ray = mi.Ray3f(mi.Point3f(*[o[:, k].astype(np.float32) for k in range(3)]),
                       mi.Vector3f(*[d[:, k].astype(np.float32) for k in range(3)]))
        si = self.scene.ray_intersect(ray)
        n = np.stack([np.array(si.n.x), np.array(si.n.y), np.array(si.n.z)], axis=1)
        hit = np.array(si.is_valid())
        return hit & (np.einsum("ij,ij->i", n, d) > 0)

    def _visible(self, o: np.ndarray, d: np.ndarray, dist: np.ndarray) -> np.ndarray:
        mi = self.mi
        ray = mi.Ray3f(mi.Point3f(*[o[:, k].astype(np.float32) for k in range(3)]),
                       mi.Vector3f(*[d[:, k].astype(np.float32) for k in range(3)]))
        ray.maxt = mi.Float(dist.astype(np.float32))
        return ~np.array(self.scene.ray_test(ray))

    def direct(self, points: np.ndarray) -> np.ndarray:
        """The include_direct term: E_sun/4 where the sun is visible, I/d^2/4 per visible light."""
        out = np.zeros((len(points), 3))
        sun = self.lighting.get("sun")
        if sun:
            d = np.repeat(np.array(sun["direction"], dtype=float)[None], len(points), axis=0)
            vis = self._visible(points, d, np.full(len(points), np.inf))
            out += vis[:, None] * 0.25 * np.array(sun["irradiance"], dtype=float)[None]
        for p in self.lighting.get("point_lights", []):
            to = np.array(p["position"], dtype=float)[None] - points
            dist = np.linalg.norm(to, axis=1)
            vis = self._visible(points, to / dist[:, None], dist * 0.9999)
            out += vis[:, None] * 0.25 * np.array(p["intensity"], dtype=float)[None] / (dist**2)[:, None]
        if self.lighting.get("spot_lights"):
            raise NotImplementedError("include_direct with spot lights")
        return out

    def _direct_emission(self, ray, sampler):
        """The emission seen directly from the ray's origin p (free space), by multiple importance
        sampling (power heuristic) of Mitsuba's emitter sampling at p and the uniform ray itself
        (density 1 / 4 pi): (1/4) w_e L_e V / pdf_e + pi (w_u - 1) L_e(first hit); added to pi times
        the path's radiance, which counts the emission the ray hits in full."""
        mi = self.mi
        import drjit as dr

        if not self._emitters or not self.emitters_at_point:  # the path's own hits count in full
            return mi.Color3f(0)
        pdf_u = 0.25 / np.pi
        it = dr.zeros(mi.Interaction3f, dr.width(ray.o))
        it.p = ray.o
        it.time = ray.time
        scene = self.scene
        si = scene.ray_intersect(ray)
        emitter = si.emitter(scene)
        hit_emission = dr.select(emitter != None, emitter.eval(si), mi.Color3f(0))  # noqa: E711 (a Dr.Jit mask)
        pdf_e_hit = scene.pdf_emitter_direction(it, mi.DirectionSample3f(scene, si, it))
        w_u = dr.square(pdf_u) / (dr.square(pdf_u) + dr.square(pdf_e_hit))
        ds, weight = scene.sample_emitter_direction(it, sampler.next_2d(), True)
        w_e = dr.select(ds.delta | (ds.pdf <= 0), 0.0, dr.square(ds.pdf) / (dr.square(ds.pdf) + dr.square(pdf_u)))
        return 0.25 * w_e * weight + np.pi * (w_u - 1.0) * hit_emission

    def estimate(self, points, spp: int, seed: int = 0, batch_rays: int = 1 << 20) -> dict:
        """A(p) at each point: ``mean`` (n, 3), ``stderr`` (n, 3), ``n`` valid samples, ``valid``
        fraction, ``seconds`` (estimation wall time, excluding scene load), ``cpu`` (CPU seconds of this
        process over all threads in that time)."""
        mi = self.mi
        import drjit as dr

        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        rng = np.random.default_rng(seed)
        start, cpu0 = time.perf_counter(), time.process_time()
        per_batch = max(1, batch_rays // spp)
        sums = np.zeros((len(points), 3))
        sq = np.zeros((len(points), 3))
        count = np.zeros(len(points))
        for b0 in range(0, len(points), per_batch):
            pts = points[b0: b0 + per_batch]
            o = np.repeat(pts, spp, axis=0)
            u = rng.random((len(o), 2))
            z = 1 - 2 * u[:, 0]
            r = np.sqrt(np.maximum(0, 1 - z * z))
            phi = 2 * np.pi * u[:, 1]
            d = np.stack([r * np.cos(phi), z, r * np.sin(phi)], axis=1)
            inside = np.zeros(len(o), dtype=bool)
            if self.validity != "none":
                inside = self._back_face(o, d)
            if self.validity == "two_sided":
                inside |= self._back_face(o, -d)
            ray = mi.Ray3f(mi.Point3f(*[o[:, k].astype(np.float32) for k in range(3)]),
                           mi.Vector3f(*[d[:, k].astype(np.float32) for k in range(3)]))
            sampler = mi.load_dict({"type": "independent", "sample_count": 1})
            sampler.seed(int(seed * 1000003 + b0) & 0x7FFFFFFF, len(o))
            L, _, _ = self.integrator.sample(self.scene, sampler, ray)
            direct = self._direct_emission(ray, sampler)
            dr.eval(L, direct)
            vals = np.pi * np.stack([np.array(L[0]), np.array(L[1]), np.array(L[2])], axis=1).astype(np.float64)
            vals += np.stack([np.array(direct[0]), np.array(direct[1]), np.array(direct[2])], axis=1)
            vals = np.where(np.isfinite(vals), vals, 0.0)
            ok = (~inside).astype(np.float64)
            k = len(pts)
            vals = vals.reshape(k, spp, 3)
            ok = ok.reshape(k, spp)
            sums[b0: b0 + k] = (vals * ok[..., None]).sum(axis=1)
            sq[b0: b0 + k] = (vals**2 * ok[..., None]).sum(axis=1)
            count[b0: b0 + k] = ok.sum(axis=1)
        n = np.maximum(count, 1)
        mean = sums / n[:, None]
        var = np.where(count[:, None] > 1, (sq - n[:, None] * mean**2) / np.maximum(count - 1, 1)[:, None], 0.0)
        var = np.maximum(var, 0)
        if self.include_direct:
            mean = mean + self.direct(points)
        seconds = time.perf_counter() - start
        return {"mean": mean, "stderr": np.sqrt(var / n[:, None]), "n": count, "valid": count / spp,
                "seconds": seconds, "cpu": time.process_time() - cpu0}
