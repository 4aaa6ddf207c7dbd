"""One preview run: stages submitted in order, results written into the working copy as they land.

Stages: ``preview`` quality first; with ``--quality final`` also ``final``, submitted once no
job of the preview stage is still queued (the farm's workers then go from the preview's last
jobs straight to the final's, and the preview never waits behind the final).  Each bake that
ends ``done`` is written at once (:func:`bakefarm.preview.previews.write_result`); its difference
pictures and summary line follow from one background thread, so drawing them (about a second
each) never holds back the next result landing; a result of a lower stage never replaces a higher one
(a final bake the farm already had can land before the preview).  A failed or cancelled bake is
reported at the end (exit code 1) after everything else has landed.
"""

from __future__ import annotations

import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from ..cli_errors import CliError
from ..farm.inputs import default_baker_version, inputs_hash, product_inputs
from ..vcs.changes import ProductKey, texture_name
from .changes import Plan, ZoneChanges
from .difference import difference_pictures
from .previews import PreviewState, write_result
from .progress import Progress
from .upload import Region, bake_status, cancel_bakes, submit_bake, upload_zones
from .workcopy import WorkCopy

__all__ = ["PreviewRun", "STAGES"]

STAGES = ("preview", "final")
TERMINAL = ("done", "failed", "cancelled")


@dataclass
class Target:
    zone: ZoneChanges
    key: ProductKey
    bakes: dict[str, dict] = field(default_factory=dict)  # quality -> the bake's latest answer
    written: int = -1  # index of the highest stage written
    ended: set[str] = field(default_factory=set)  # stages whose bake ended (landed or not)


class PreviewRun:
    def __init__(self, wc: WorkCopy, client, plan: Plan, *, last: str = "preview", region: Region | None = None,
                 out=None, progress: Progress | None = None, interval: float = 0.25):
        self.wc, self.client, self.plan = wc, client, plan
        self.stages = STAGES[:STAGES.index(last) + 1]
        self.region = region
        self.out = out or sys.stdout
        self.progress = progress or Progress()
        self.interval = interval
        self.targets = [Target(z, k) for z, k in plan.selected]
        self.stage = -1
        self.failures: list[str] = []
        self.state = PreviewState(wc)
        self.label = ", ".join(dict.fromkeys(z.name for z, _ in plan.selected))
        # one thread draws the difference pictures in landing order (matplotlib in one thread only)
        self._pictures = ThreadPoolExecutor(max_workers=1, thread_name_prefix="preview-pictures")
        self._say_lock = threading.Lock()

    def say(self, line: str) -> None:
        with self._say_lock:
            self.progress.clear()
            print(line, file=self.out, flush=True)

    # ------------------------------------------------------------------ submitting
    def start(self) -> None:
        up = upload_zones(self.client, [z for z in self.plan.zones if z.selected])
        self.say(f"uploaded {up.files} file{'s' if up.files != 1 else ''}, {up.bytes} bytes "
                 f"({up.already} already on the farm)")
        self._submit_next()

    def _submit_next(self) -> None:
        self.stage += 1
        quality = self.stages[self.stage]
        ref = f"preview of {self.plan.head[:12]}"
        for t in self.targets:
            b = submit_bake(self.client, t.zone, t.key, quality, region=self.region, base_commit=self.plan.head,
                            ref=ref)
            t.bakes[quality] = b
            note = " (the farm has these inputs: reusing that bake)" if b.get("deduplicated") else ""
            self.say(f"queued {t.key} at {quality} quality: bake {b['bake_id'][:8]}, {b['jobs']} jobs{note}")
        self.progress.reset()

    def bake_ids(self) -> list[str]:
        return [b["bake_id"] for t in self.targets for b in t.bakes.values()]

    def cancel_candidates(self) -> list[str]:
        """This run's bakes that have not ended."""
        return [b["bake_id"] for t in self.targets for q, b in t.bakes.items() if q not in t.ended]

    def cancel_ids(self, bake_ids: list[str]) -> list[str]:
        return cancel_bakes(self.client, bake_ids)

    def cancel(self) -> list[str]:
        """Cancel this run's bakes that have not ended (the farm keeps done jobs' results)."""
        return self.cancel_ids(self.cancel_candidates())

    # ------------------------------------------------------------------ landing
    def _land(self, t: Target, quality: str, bake: dict) -> None:
        idx = self.stages.index(quality)
        if idx <= t.written:
            self.say(f"{t.key}: {quality} result not written (a higher quality is already in place)")
            return
        lighting = t.zone.lighting(t.key)
        doc = product_inputs(t.zone.zone, lighting, t.key.product, quality=quality, samples=None,
                             baker=default_baker_version())
        region = self.region.to_list() if self.region is not None else None
        files = write_result(self.client, self.wc, self.state, t.key, bake, head=self.plan.head, quality=quality,
                             region=region, inputs_doc=doc, inputs_key=inputs_hash(doc))
        t.written = idx
        rel = files[0].relative_to(self.wc.root).as_posix()
        self.say(f"wrote {rel} ({quality} quality, bake {bake['bake_id'][:8]}) and {len(files) - 1} more "
                 f"file{'s' if len(files) != 2 else ''} beside it")
        # the bytes just written: a later stage may replace the file before the pictures are drawn
        after = files[0].read_bytes()
        self._pictures.submit(self._draw, t.key, after)

    def _draw(self, key: ProductKey, after: bytes) -> None:
        try:
            self.say(self._difference(key, after))
        except Exception as e:  # the result is in place; only its pictures are missing
            self.say(f"{key}: no difference pictures ({type(e).__name__}: {e})")

    def _difference(self, key: ProductKey, after: bytes) -> str:
        label = f"{key.zone} {key.tod or 'geom'} {key.product}"
        tex = key.texture_path(self.wc.baked_dir)
        before = self.wc.read(self.plan.head, [tex])[tex]
        if before is None:
            return f"{label}: new (nothing checked in to compare with)"
        out = self.state.pictures_dir(key)
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=out, prefix=".before-") as tmp:
            path = Path(tmp) / texture_name(key.product)
            path.write_bytes(before)
            after_path = Path(tmp) / f"after-{texture_name(key.product)}"
            after_path.write_bytes(after)
            line, pics = difference_pictures(key.product, path, after_path, out, label)
        where = f"; pictures in {out.relative_to(self.wc.root) if out.is_relative_to(self.wc.root) else out}"
        return line + (where if pics else "")

    def step(self) -> bool:
        """Poll once: write what landed, submit the next stage when due.  True: the run is over."""
        quality = self.stages[self.stage]
        rows = []
        for t in self.targets:
            for q, b in list(t.bakes.items()):
                if q in t.ended:
                    if q == quality:
                        rows.append(b)
                    continue
                b = t.bakes[q] = bake_status(self.client, b["bake_id"])
                if q == quality:
                    rows.append(b)
                if b["state"] == "done":
                    t.ended.add(q)
                    self._land(t, q, b)
                elif b["state"] in TERMINAL:
                    t.ended.add(q)
                    self.failures.append(f"{t.key} {q}: bake {b['bake_id'][:8]} {b['state']}"
                                         + (f": {b['message']}" if b.get("message") else ""))
                    self.say(f"{self.failures[-1]}")
        landed = sum(1 for t in self.targets if quality in t.ended)
        self.progress.update(self.label, rows, landed)
        if self.stage + 1 < len(self.stages):
            if all(q in t.ended or t.bakes[q]["progress"].get("queued", 0) == 0
                   for t in self.targets for q in (quality,)):
                self._submit_next()
            return False
        return all(all(q in t.ended for q in t.bakes) for t in self.targets)

    def wait(self, *, stop=None) -> None:
        """Step until the run is over (or ``stop()`` is true); failures raise CliError at the end."""
        while not self.step():
            if stop is not None and stop():
                self._pictures.shutdown(wait=False, cancel_futures=True)
                return
            time.sleep(self.interval)
        self.progress.clear()
        self.finish()

    def finish(self) -> None:
        self._pictures.shutdown(wait=True)  # every landed result's pictures and summary line first
        if self.failures:
            raise CliError(f"preview: {len(self.failures)} bake{'s' if len(self.failures) > 1 else ''} did not "
                           f"finish: {'; '.join(self.failures)}")
