"""A local bake: validate, plan, run the C++ worker once, stitch, fill, write slices.

Output folder layout::

    DIR/jobs/jobs.jsonl               every job of the run (docs/job-format.md)
    DIR/tiles/<job_id>.exr            raw tile results from bakefarm-worker
    DIR/slices/<product>_L<k>.exr     filled level slices (docs/slices.md)
    DIR/previews/<product>_L<k>.png   tonemapped previews
    DIR/manifest.json                 inputs' hashes, settings, outputs' hashes
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import __version__
from .error_preview import write_error_preview_png
from .estimators import AO_SETTINGS_KEY, product_description, quality_settings
from .plan import PRODUCTS, group_jobs, join_times, parse_products, plan_jobs, write_jobs
from .slices import (
    FillResult,
    LevelImage,
    SliceError,
    fill_level,
    level_from,
    slice_attributes,
    stitch_level,
    write_preview_png,
    write_slice_exr,
)
from .texture import TextureError, assemble, slice_set
from .zones import Lighting, content_hash, load_lighting, load_zone, sha256_file

__all__ = [
    "BakeError",
    "WorkerError",
    "BakeResult",
    "MANIFEST_SCHEMA",
    "repo_root",
    "find_worker",
    "run_worker",
    "bake",
    "bake_times",
    "one_pass_default",
    "write_outputs",
]

MANIFEST_SCHEMA = "bakefarm.manifest/1"
WORKER_NAME = "bakefarm-worker"


class BakeError(Exception):
    """A bake could not run or finish (not an input problem)."""


class WorkerError(BakeError):
    """bakefarm-worker failed.  ``bad_input`` when it exited with code 2."""

    def __init__(self, message: str, returncode: int, stderr: str):
        super().__init__(message)
        self.returncode = returncode
        self.stderr = stderr

    @property
    def bad_input(self) -> bool:
        return self.returncode == 2


@dataclass
class PreparedLevel:
    """A level stitched and filled before :func:`write_outputs` (the farm does it as the level's
    last tile lands), with the slice and preview it wrote (None: not written yet)."""

    image: LevelImage
    fill: FillResult
    slice_path: Path | None = None
    preview_path: Path | None = None
    error_path: Path | None = None  # its error preview (bakefarm.error_preview), irradiance and ao


def _reread_slices() -> bool:
    """``BAKEFARM_ASSEMBLY=reference``: the textures from the slice files read back, as before
    issue 14 (the benchmarks' baseline; the bytes are the same)."""
    return os.environ.get("BAKEFARM_ASSEMBLY") == "reference"


@dataclass
class BakeResult:
    out_dir: Path
    manifest: Path
    jobs: list[dict]
    slices: list[Path] = field(default_factory=list)
    previews: list[Path] = field(default_factory=list)
    manifest_data: dict = field(default_factory=dict)
    textures: dict[str, Path] = field(default_factory=dict)  # product -> assembled texture


def repo_root() -> Path:
    """The repository this package lives in (``<repo>/scheduler/bakefarm``)."""
    return Path(__file__).resolve().parents[2]


def _usable(p: Path) -> bool:
    return p.is_file() and os.access(p, os.X_OK)


def find_worker(explicit: str | Path | None = None) -> Path:
    """``--worker``, else ``$BAKEFARM_WORKER``, else ``<repo>/build/baker-worker/bakefarm-worker``,
    else ``bakefarm-worker`` on PATH."""
    if explicit:
        p = Path(explicit)
        if not _usable(p):
            raise BakeError(f"--worker {explicit}: not an executable file")
        return p.absolute()
    env = os.environ.get("BAKEFARM_WORKER")
    if env:
        p = Path(env)
        if not _usable(p):
            raise BakeError(f"BAKEFARM_WORKER={env}: not an executable file")
        return p.absolute()
    built = repo_root() / "build" / "baker-worker" / WORKER_NAME
    if _usable(built):
        return built
    found = shutil.which(WORKER_NAME)
    if found:
        return Path(found)
    raise BakeError(
        f"{WORKER_NAME} not found: build it (expected at {built}), put it on PATH, "
        "set BAKEFARM_WORKER or pass --worker PATH"
    )


def _tail(text: str, lines: int = 20) -> str:
    parts = [ln.rstrip() for ln in text.strip().splitlines() if ln.strip()]
    return " | ".join(parts[-lines:])


def run_worker(
    worker: Path | str,
    jobs_path: Path,
    tiles_dir: Path,
    jobs: Sequence[dict],
    threads: int | None = None,
    on_progress: Callable[[int, int], None] | None = None,
) -> dict[str, dict]:
    """Run ``bakefarm-worker bake --jobs`` once; returns ``{job_id: done event}``.

    ``on_progress(rows_done, rows_total)`` is called as JSON-lines progress arrives.
    """
    total_rows = {j["job_id"]: int(j["tile"]["height"]) for j in jobs}
    grand_total = sum(total_rows.values())
    done_rows = {k: 0 for k in total_rows}
    finished: dict[str, dict] = {}
    cmd = [str(worker), "bake", "--jobs", str(jobs_path), "--out-dir", str(tiles_dir)]
    if threads is not None:
        cmd += ["--threads", str(int(threads))]
    with tempfile.TemporaryFile(mode="w+b") as err:
        try:
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, stdin=subprocess.DEVNULL)
        except OSError as e:
            raise BakeError(f"cannot run {worker}: {e.strerror or e}") from None
        assert proc.stdout is not None
        try:
            for raw in proc.stdout:
                try:
                    ev = json.loads(raw)
                except (ValueError, UnicodeDecodeError):
                    continue  # not a progress line
                if not isinstance(ev, dict):
                    continue
                jid = ev.get("job_id")
                if jid not in total_rows:
                    continue
                if ev.get("event") == "progress":
                    try:
                        d = int(ev.get("done", 0))
                    except (TypeError, ValueError):
                        continue
                    done_rows[jid] = max(done_rows[jid], min(d, total_rows[jid]))
                elif ev.get("event") == "done":
                    done_rows[jid] = total_rows[jid]
                    finished[jid] = ev
                else:
                    continue
                if on_progress:
                    on_progress(sum(done_rows.values()), grand_total)
            rc = proc.wait()
        except BaseException:
            proc.kill()
            proc.wait()
            raise
        err.seek(0)
        stderr = err.read().decode("utf-8", errors="replace")
    if rc != 0:
        what = "rejected the jobs" if rc == 2 else "failed"
        detail = _tail(stderr) or "(no error output)"
        raise WorkerError(f"{WORKER_NAME} {what} (exit code {rc}): {detail}", rc, stderr)
    return finished


def _nearest(k: int, have: Sequence[int]) -> int | None:
    if not have:
        return None
    return min(have, key=lambda j: (abs(j - k), j))


def bake(
    zone_dir: Path | str,
    tod: str | None,
    out_dir: Path | str,
    *,
    quality: str = "preview",
    products: Sequence[str] | str = PRODUCTS,
    samples: int | None = None,
    threads: int | None = None,
    worker: str | Path | None = None,
    progress: bool = True,
) -> BakeResult:
    """Bake one zone (and time of day) locally into ``out_dir``.  See the module docstring."""
    products = parse_products(products)
    zone = load_zone(zone_dir)
    lighting: Lighting | None = None
    if tod is not None:
        lighting = load_lighting(zone, tod)
    elif "irradiance" in products:
        raise BakeError("the irradiance product needs a time of day (--tod NAME)")
    if quality not in dict(zone.quality):
        raise BakeError(f"unknown quality {quality!r} (expected {', '.join(dict(zone.quality))})")
    if samples is not None and samples < 1:
        raise BakeError(f"samples must be at least 1, got {samples}")
    if threads is None:
        threads = os.cpu_count() or 1
    exe = find_worker(worker)

    out = Path(out_dir).absolute()
    jobs = plan_jobs(zone, lighting if "irradiance" in products else None, products, quality,
                     samples=samples)
    jobs_path = write_jobs(jobs, out / "jobs" / "jobs.jsonl")
    tiles_dir = out / "tiles"
    tiles_dir.mkdir(parents=True, exist_ok=True)
    for j in jobs:  # never stitch a stale tile from an earlier run
        (tiles_dir / f"{j['job_id']}.exr").unlink(missing_ok=True)

    _run(exe, jobs_path, tiles_dir, jobs, threads, f"{zone.name} {tod or 'geom'} {','.join(products)}", progress)
    return write_outputs(zone, lighting, products, quality, jobs, tiles_dir, out)


def _run(exe: Path, jobs_path: Path, tiles_dir: Path, jobs: Sequence[dict], threads: int | None, label: str,
         progress: bool) -> None:
    """One run of the worker over ``jobs_path``; ``jobs``: the jobs whose tiles it writes (for the
    progress bar)."""
    if not progress:
        run_worker(exe, jobs_path, tiles_dir, jobs, threads)
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    total = sum(int(j["tile"]["height"]) for j in jobs)
    bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("rows"), TimeElapsedColumn(), TimeRemainingColumn(),
                   console=Console(stderr=True))
    with bar:
        task = bar.add_task(label, total=total)
        run_worker(exe, jobs_path, tiles_dir, jobs, threads, lambda d, t: bar.update(task, completed=d))
        bar.update(task, completed=total)


def one_pass_default() -> bool:
    """Whether :func:`bake_times` bakes the times of day of a tile in one pass: yes, unless
    ``BAKEFARM_TIMES_ONE_PASS=0`` (each time's bytes are the same either way; one pass is faster,
    docs/results.md "All times of day in one pass")."""
    return os.environ.get("BAKEFARM_TIMES_ONE_PASS", "1") != "0"


def bake_times(
    zone_dir: Path | str,
    tods: Sequence[str],
    out_dir: Path | str,
    *,
    quality: str = "preview",
    products: Sequence[str] | str = PRODUCTS,
    samples: int | None = None,
    threads: int | None = None,
    worker: str | Path | None = None,
    progress: bool = True,
    one_pass: bool | None = None,
) -> dict[str, BakeResult]:
    """Bake several times of day of one zone with one run of the worker: ``out_dir/<tod>/`` is,
    byte for byte, what ``bake(zone_dir, tod, out_dir/<tod>)`` writes.  With ``one_pass``
    (default :func:`one_pass_default`) the irradiance jobs of a tile bake every time of day in
    one pass whose paths they share (bakefarm.plan.join_times); ao and height are baked once for
    all.  The worker's own jobs and tiles are kept in ``out_dir/times/``."""
    tods = list(tods)
    if not tods:
        raise BakeError("bake_times: no time of day given")
    if len(set(tods)) != len(tods):
        raise BakeError(f"bake_times: a time of day is named twice ({', '.join(tods)})")
    products = parse_products(products)
    zone = load_zone(zone_dir)
    lightings = [load_lighting(zone, tod) for tod in tods]
    if quality not in dict(zone.quality):
        raise BakeError(f"unknown quality {quality!r} (expected {', '.join(dict(zone.quality))})")
    if samples is not None and samples < 1:
        raise BakeError(f"samples must be at least 1, got {samples}")
    if threads is None:
        threads = os.cpu_count() or 1
    exe = find_worker(worker)
    if one_pass is None:
        one_pass = one_pass_default()

    out = Path(out_dir).absolute()
    plans = [plan_jobs(zone, lit if "irradiance" in products else None, products, quality, samples=samples)
             for lit in lightings]
    flat = list({j["job_id"]: j for p in plans for j in p}.values())  # ao, height: once
    work = out / "times"
    jobs_path = write_jobs(join_times(plans) if one_pass else flat, work / "jobs" / "jobs.jsonl")
    tiles_dir = work / "tiles"
    tiles_dir.mkdir(parents=True, exist_ok=True)
    for j in flat:  # never stitch a stale tile from an earlier run
        (tiles_dir / f"{j['job_id']}.exr").unlink(missing_ok=True)
    _run(exe, jobs_path, tiles_dir, flat, threads, f"{zone.name} {','.join(tods)} {','.join(products)}", progress)

    results: dict[str, BakeResult] = {}
    for tod, lit, jobs in zip(tods, lightings, plans, strict=True):
        tod_out = out / tod
        write_jobs(jobs, tod_out / "jobs" / "jobs.jsonl")
        tod_tiles = tod_out / "tiles"
        tod_tiles.mkdir(parents=True, exist_ok=True)
        for j in jobs:  # the folder of a bake of this time alone
            dst = tod_tiles / f"{j['job_id']}.exr"
            dst.unlink(missing_ok=True)
            shutil.copyfile(tiles_dir / f"{j['job_id']}.exr", dst)
        results[tod] = write_outputs(zone, lit, products, quality, jobs, tod_tiles, tod_out)
    return results


def manifest_fields(zone, lighting: Lighting | None, products: Sequence[str], quality: str, samples: int,
                    baker_version, min_valid_fraction: float) -> dict[str, Any]:
    """What a bake's manifest.json says of its inputs and settings (before its fill and outputs):
    written by :func:`write_outputs` and, for a region bake's description to equal a whole-zone
    bake's, by :func:`bakefarm.farm.region_output.bake_manifest`."""
    lit = lighting if lighting is not None and "irradiance" in products else None
    inputs: dict[str, str] = {}
    for f in zone.input_files():
        inputs[Path(f).resolve().relative_to(zone.root.resolve()).as_posix()] = sha256_file(f)
    input_hash: dict[str, str] = {"geometry": zone.geometry_hash()}
    if lit is not None:
        for f in lit.input_files():
            inputs[Path(f).resolve().relative_to(zone.root.resolve()).as_posix()] = sha256_file(f)
        input_hash["lighting"] = content_hash(lit.input_files(), root=zone.root)
    input_hash["all"] = content_hash([zone.root / k for k in inputs], root=zone.root)
    return {
        "schema": MANIFEST_SCHEMA,
        "zone": zone.name,
        "tod": lit.name if lit is not None else None,
        "products": list(products),
        "quality": quality,
        "resolution": zone.resolution,
        "bounds": zone.bounds.to_job(),
        "datum": ({"crs": zone.datum.crs, "origin": list(zone.datum.origin)} if zone.datum else None),
        "levels": [float(h) for h in zone.levels],
        "samples": samples,
        "seed": zone.bake.seed,
        "settings": {
            "max_bounces": zone.bake.max_bounces,
            "include_direct": zone.bake.include_direct,
            "ao_radius": zone.bake.ao_radius,
            "min_valid_fraction": min_valid_fraction,
            # the estimator of the quality (bakefarm.estimators), irradiance only
            **quality_settings(quality, lit.to_job() if lit is not None else None, None, zone),
            # AO's own at final (its texture's description takes them)
            **({AO_SETTINGS_KEY: ao} if "ao" in products and (ao := product_description("ao", quality, zone.num_levels))
               else {}),
        },
        "baker_version": baker_version,
        "scheduler_version": __version__,
        "inputs": dict(sorted(inputs.items())),
        "input_hash": input_hash,
    }


def write_outputs(zone, lighting: Lighting | None, products: Sequence[str], quality: str,
                  jobs: list[dict], tiles_dir: Path, out: Path, *,
                  prepared: Mapping[tuple[str, int], PreparedLevel] | None = None) -> BakeResult:
    """Stitch and fill the tiles ``tiles_dir/<job_id>.exr`` of ``jobs`` into ``out``: slices,
    previews and manifest.json.  The local bake and the farm (which fetches the tiles from
    its blob store) both end here, so the same tiles give the same bytes.  ``prepared`` holds
    levels the farm stitched and filled (and whose slice and preview it wrote into ``out``)
    while the bake ran (bakefarm.farm.stream): they are not done again."""
    prepared = prepared or {}
    out = Path(out)
    n_samples = jobs[0]["samples"] if jobs else zone.samples(quality)
    mvf = zone.bake.min_valid_fraction
    slices_dir, previews_dir = out / "slices", out / "previews"
    for product in products:  # drop outputs of an earlier run with more levels
        for d, ext in ((slices_dir, "exr"), (previews_dir, "png")):
            if d.is_dir():
                for p in d.glob(f"{product}_L*.{ext}"):
                    if not any(p in (lv.slice_path, lv.preview_path, lv.error_path) for lv in prepared.values()):
                        p.unlink()

    result = BakeResult(out, out / "manifest.json", jobs)
    fill_info: list[dict] = []
    baker_versions: set[str] = set()
    groups = group_jobs(jobs)
    # each product's own samples (bakefarm.estimators.product_samples): what its slices say, as a
    # farm bake of that product alone says
    product_n = {p: int(g[0]["samples"]) for (p, _), g in groups.items()}
    slice_sets: dict[str, Any] = {}
    for product in products:
        levels: dict[int, LevelImage] = {}
        with_values: list[int] = []
        passes: dict[int, int] = {}
        for (p, k), gjobs in groups.items():
            if p != product:
                continue
            if (product, k) in prepared:
                filled, res = prepared[(product, k)].image, prepared[(product, k)].fill
            else:
                try:
                    img = stitch_level(product, k, zone.level_size(k),
                                       [(j, tiles_dir / f"{j['job_id']}.exr") for j in gjobs])
                except SliceError as e:
                    raise BakeError(f"{WORKER_NAME} output: {e}") from None
                filled, res = fill_level(img, mvf)
            if "baker_version" in filled.attrs:
                baker_versions.add(str(filled.attrs["baker_version"]))
            levels[k] = filled
            passes[k] = res.passes
            if not res.empty:
                with_values.append(k)
        if product != "height":
            for k in sorted(levels):
                if k not in with_values:
                    src = _nearest(k, with_values)
                    levels[k] = level_from(levels[k], levels[src] if src is not None else None)
        images, headers = [], []
        for k in sorted(levels):
            img = levels[k]
            attrs = slice_attributes(zone, img, samples=product_n.get(product, n_samples), seed=zone.bake.seed,
                                     baker_version=img.attrs.get("baker_version", "unknown"),
                                     tod=lighting.name if lighting and product == "irradiance" else None,
                                     min_valid_fraction=mvf)
            done = prepared.get((product, k))
            if done is not None and done.slice_path is not None and img is done.image:  # written while baking
                result.slices.append(done.slice_path)
                result.previews.append(done.preview_path)
            else:
                result.slices.append(write_slice_exr(slices_dir / f"{product}_L{k}.exr", img, attrs))
                result.previews.append(write_preview_png(previews_dir / f"{product}_L{k}.png", img))
            if product != "height":  # the stated error (bakefarm.error_preview)
                if done is not None and done.error_path is not None and img is done.image:
                    result.previews.append(done.error_path)
                else:
                    result.previews.append(write_error_preview_png(previews_dir / f"{product}_error_L{k}.png", img))
            images.append(img)
            headers.append(attrs)
            fill_info.append({
                "product": product,
                "level": k,
                "size": img.size,
                "filled_texels": int(img.filled.sum()) if img.filled is not None else 0,
                "passes": passes[k],
                "had_values": k in with_values,
                "from_level": img.source_level,
            })
        slice_sets[product] = slice_set(product, images, headers)

    baker_version = sorted(baker_versions)[0] if len(baker_versions) == 1 else sorted(baker_versions) or None
    manifest: dict[str, Any] = {
        **manifest_fields(zone, lighting, products, quality, n_samples, baker_version, mvf),
        "fill": fill_info,
        "outputs": [
            {"path": p.relative_to(out).as_posix(), "sha256": sha256_file(p)}
            for p in result.slices + result.previews
        ],
    }
    # the bake ends by assembling the textures the game loads (bakefarm.texture)
    try:
        tex = assemble(out, out, products=products, manifest=manifest, zone=zone.name,
                       write_manifest=False, slices=None if _reread_slices() else slice_sets)
    except TextureError as e:
        raise BakeError(f"assembly: {e}") from None
    result.textures = dict(tex.textures)
    result.previews += tex.previews
    manifest["outputs"] += [{"path": p.relative_to(out).as_posix(), "sha256": sha256_file(p)}
                            for p in list(tex.textures.values()) + tex.previews]
    tmp = result.manifest.with_name("manifest.json.tmp")
    tmp.write_text(json.dumps(manifest, indent=2, sort_keys=False) + "\n", encoding="utf-8")
    tmp.replace(result.manifest)
    result.manifest_data = manifest
    return result
