"""The watcher: fetch, walk the new first-parent commits, plan, bake, check in (docs/vcs.md).

One :meth:`Watcher.step`:

1. **fetch** the branch (when due: every ``poll_interval_s``, or at once after a webhook);
2. **walk** the first-parent commits after the last processed one, oldest first, skipping the
   farm's own check-ins; when the history no longer contains the last processed commit
   (force-push), plan from the tree of the head instead and say so in the log;
3. **plan** each commit (:class:`bakefarm.vcs.changes.Planner`): affected products with their
   inputs hash.  A product that is already baked at the head with that hash needs nothing; one
   whose hash has a finished result (an earlier bake, e.g. after a revert) is checked in from
   it without baking; otherwise it is submitted.  A product that an older commit is still
   baking with other inputs supersedes that bake: its queued jobs are cancelled, whatever
   finishes is kept as cache, and it is never checked in.  A product that does not validate
   fails at once with the validator's message (log, watcher status, farm status);
4. **poll** the bakes; **check in** the products of one source commit together once all of
   them have finished or failed (or after ``group_wait_s``), with the removals of deleted zones
   and times of day that commit brought (:class:`bakefarm.vcs.checkin.Checkin`).

State (the last processed commit, bakes in flight, recent check-ins and failures) is a JSON
file written atomically after every change; all of it can be rebuilt by planning from the
tree, which compares inputs hashes with the checked-in manifests.  A product in flight is
:class:`bakefarm.states.ProductStage` ``baking`` or ``ready``; every change of it is checked
against ``PRODUCT_TRANSITIONS`` (it leaves the file checked in, superseded or failed).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from ..states import PRODUCT_TRANSITIONS, BackendState, ProductStage
from .backend import Backend, BakeRequest, ResultError, package_result
from .changes import CommitPlan, Planner, ProductKey, ProductState, is_farm_commit
from .checkin import Checkin, CheckinOutcome, ProductResult
from .config import VcsConfig
from .repo import AssetRepo, RepoError
from .staging import Stager

__all__ = ["Watcher", "STATE_SCHEMA"]

log = logging.getLogger("bakefarm.vcs")
P = ProductStage
_move = PRODUCT_TRANSITIONS.check

STATE_SCHEMA = "bakefarm.vcs-state/1"
_KEEP = 50  # recent check-ins / failures / events kept in the state
DELIVERIES_KEPT = 1000  # webhook delivery ids remembered (replays of older ones fetch once more: harmless)


class Watcher:
    def __init__(self, config: VcsConfig, backend: Backend, *, repo: AssetRepo | None = None,
                 clock=time.time):
        self.config = config
        self.backend = backend
        self.repo = repo or AssetRepo(config)
        self.planner = Planner(self.repo, config)
        self.checkin = Checkin(self.repo, self.planner, config)
        # ready products fetched, written and pushed ahead (on its own thread once start()ed)
        self.stager = Stager(self.checkin.staging, self._fetch_files, threaded=False)
        self.clock = clock
        self._lock = threading.RLock()
        self._fetch_now = threading.Event()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._next_fetch = 0.0
        self._triggers: list[str] = []  # reasons, appended by other threads (list.append is atomic)
        self.state = self._load()
        # webhook delivery ids ("<provider>:<id>", oldest first): written by server threads, saved
        # with the state by the next step (which the first delivery of an id triggers at once)
        self._deliveries_lock = threading.Lock()
        self._save_lock = threading.Lock()
        self._deliveries: list[str] = [d for d in self.state.get("deliveries", []) if isinstance(d, str)]
        self._delivery_set = set(self._deliveries)
        self._published = json.dumps(self.state)
        self.errors = 0

    # ------------------------------------------------------------------ state
    def _empty(self) -> dict:
        return {"schema": STATE_SCHEMA, "repo": self.config.display_repo, "branch": self.config.branch,
                "last_commit": None, "products": {}, "groups": {}, "checkins": [], "failures": [],
                "events": [], "fetches": 0, "deliveries": []}

    def _load(self) -> dict:
        p = Path(self.config.state_path)
        if p.is_file():
            try:
                doc = json.loads(p.read_text(encoding="utf-8"))
                if doc.get("schema") == STATE_SCHEMA and doc.get("repo") in (self.config.display_repo,
                                                                             self.config.repo) \
                        and doc.get("branch") == self.config.branch:
                    base = self._empty()
                    base.update(doc)
                    base["repo"] = self.config.display_repo  # never the credentials of the URL
                    base["products"] = self._stages(p, base.get("products") or {})
                    return base
                log.warning(f"{p}: state of another repository or branch: starting afresh",
                            extra={"event": "vcs_state_reset"})
            except (OSError, ValueError) as e:
                log.warning(f"{p}: unreadable state ({e}): starting afresh", extra={"event": "vcs_state_reset"})
        return self._empty()

    @staticmethod
    def _stages(path: Path, products: dict) -> dict:
        """The products in flight of a loaded state, their ``state`` as ProductStage; an entry
        in no stored stage (a hand-edited file) is dropped with a warning (planning from the
        tree finds what it missed)."""
        out = {}
        for k, e in products.items():
            stage = e.get("state") if isinstance(e, dict) else None
            if stage in (P.BAKING, P.READY):
                out[k] = dict(e, state=P(stage))
            else:
                log.warning(f"{path}: product {k} in unknown state {stage!r}: dropped",
                            extra={"event": "vcs_state_reset"})
        return out

    def _save(self) -> None:
        with self._deliveries_lock:
            self.state["deliveries"] = list(self._deliveries)
        p = Path(self.config.state_path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + ".tmp")
        text = json.dumps(self.state, indent=1, sort_keys=True)
        with self._save_lock:
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, p)
        self._published = text

    def first_delivery(self, provider: str, delivery: str) -> bool:
        """True the first time a webhook delivery id is seen (then remembered), False for a replay."""
        key = f"{provider}:{delivery}"
        with self._deliveries_lock:
            if key in self._delivery_set:
                return False
            self._deliveries.append(key)
            self._delivery_set.add(key)
            while len(self._deliveries) > DELIVERIES_KEPT:
                self._delivery_set.discard(self._deliveries.pop(0))
        return True

    def _event(self, level: str, msg: str, event: str, **fields) -> None:
        getattr(log, level)(msg, extra={"event": event, **fields})
        ev = {"at": self.clock(), "level": level, "event": event, "msg": msg}
        ev.update({k: v for k, v in fields.items() if isinstance(v, (str, int, float, type(None)))})
        self.state["events"] = (self.state["events"] + [ev])[-_KEEP * 4:]

    def snapshot(self) -> dict:
        """The state as of the end of the last step (thread-safe, never waits for a step)."""
        return json.loads(self._published)

    # ------------------------------------------------------------------ thread
    def start(self) -> None:
        if self._thread is not None:
            return
        self.stager.threaded = True
        self._thread = threading.Thread(target=self._loop, name="bakefarm-vcs-watcher", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 30.0) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
        self.stager.stop(timeout)

    def trigger(self, reason: str = "webhook") -> None:
        """Fetch at once (a webhook said the branch moved).  Any thread."""
        log.info(f"fetch triggered ({reason})", extra={"event": "vcs_trigger"})
        self._triggers.append(reason)
        self._fetch_now.set()
        self._wake.set()

    def kick(self) -> None:
        """Look at the bakes now (a bake finished)."""
        self._wake.set()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self.step()
                self.errors = 0
            except Exception as e:  # keep watching: a fetch or push failure is retried
                self.errors += 1
                log.exception(f"watcher step failed: {type(e).__name__}: {e}", extra={"event": "vcs_error"})
            busy = bool(self.state["products"]) or bool(self.state["groups"])
            wait = max(0.05, min(self._next_fetch - time.monotonic(), 0.25 if busy else self.config.poll_interval_s))
            if self.errors:
                wait = min(max(wait, 2.0 ** min(self.errors, 6)), 60.0)
            self._wake.wait(wait)
            self._wake.clear()

    # ------------------------------------------------------------------ one step
    def step(self, *, fetch: bool | None = None) -> dict:
        """Fetch (if due or ``fetch``), plan new commits, poll bakes, check in. Returns a summary."""
        with self._lock:
            summary: dict[str, Any] = {"planned": [], "checkins": []}
            due = fetch if fetch is not None else (self._fetch_now.is_set() or time.monotonic() >= self._next_fetch)
            while self._triggers:
                reason = self._triggers.pop(0)
                ev = {"at": self.clock(), "level": "info", "event": "vcs_trigger", "msg": f"fetch triggered ({reason})"}
                self.state["events"] = (self.state["events"] + [ev])[-_KEEP * 4:]
            if due:
                self._fetch_now.clear()
                self._next_fetch = time.monotonic() + self.config.poll_interval_s
                summary["planned"] = self._fetch_and_plan()
            self._poll()
            summary["checkins"] = self._checkins()
            self._save()
            return summary

    def _fetch_and_plan(self) -> list[str]:
        t_fetch = self.clock()
        head = self.repo.fetch()
        self.state["fetches"] = self.state.get("fetches", 0) + 1
        last = self.state.get("last_commit")
        if head is None:
            if last is not None:
                self._event("warning", f"branch {self.config.branch} is gone from {self.config.display_repo}",
                            "vcs_no_branch")
            return []
        if head == last:
            return []
        walk = self.repo.first_parent_walk(last, head)
        detected = self.clock()
        planned: list[str] = []
        if walk.replan:
            level = "info" if last is None else "warning"
            self._event(level, f"{walk.why}: re-planning from the tree of {head[:12]}", "vcs_replan",
                        commit=head)
            t0 = time.monotonic()
            plan = self.planner.plan_tree(head)
            self._apply(plan, head, detected, time.monotonic() - t0, t_fetch)
            planned.append(head)
        else:
            prev = walk.base
            for sha in walk.commits:
                commit = self.repo.commit(sha)
                if is_farm_commit(commit, self.config):
                    self._event("debug", f"{sha[:12]} is a farm check-in: not planned", "vcs_skip_farm", commit=sha)
                    prev = sha
                    continue
                t0 = time.monotonic()
                plan = self.planner.plan_diff(prev, sha)
                self._apply(plan, head, detected, time.monotonic() - t0, t_fetch)
                planned.append(sha)
                prev = sha
        self.state["last_commit"] = head
        return planned

    # ------------------------------------------------------------------ planning -> bakes
    def _apply(self, plan: CommitPlan, head: str, detected: float, plan_s: float, fetched: float) -> None:
        c = self.config
        sha = plan.commit
        products = self.state["products"]
        group = {"keys": [], "removals": [], "detected_at": detected, "fetched_at": fetched,
                 "plan_seconds": plan_s, "created_at": self.clock(), "from_tree": plan.from_tree}
        if plan.empty:
            self._event("info", f"{self.repo.describe(sha)}: nothing to bake", "vcs_planned", commit=sha)
            return
        # deleted zones / times of day: their bakes in flight are superseded
        for folder in plan.removed:
            for k in list(products):
                if ProductKey.parse(k).folder(c.baked_dir) == folder or \
                        ProductKey.parse(k).folder(c.baked_dir).startswith(folder + "/"):
                    self._supersede(k, sha, "its zone or time of day was deleted")
            group["removals"].append(folder)
        bake_n = cache_n = fail_n = 0
        for key, st in sorted(plan.products.items(), key=lambda kv: kv[0].sort_key()):
            k = str(key)
            prev = products.get(k)
            if prev is not None:
                if st.ok and prev.get("inputs_hash") == st.inputs_hash and prev["state"] in (P.BAKING, P.READY):
                    continue  # the same inputs are already on their way
                self._supersede(k, sha, "a newer commit changed its inputs")
            if not st.ok:
                fail_n += 1
                self._fail(key, sha, st.error or "invalid", None)
                continue
            if self.planner.baked_hash(head, key) == st.inputs_hash:
                self._event("info", f"{key}: already baked with inputs {st.inputs_hash[:12]}", "vcs_up_to_date",
                            product=k, commit=sha)
                continue
            req = self._request(sha, key, st)
            entry = {"inputs_hash": st.inputs_hash, "source_commit": sha, "state": _move(None, P.BAKING),
                     "handle": None, "message": "", "cached": False, "submitted_at": self.clock(), "inputs": st.doc,
                     "zone_tree": st.zone_tree}
            try:
                handle = self.backend.cached(req)
                if handle is not None:
                    entry.update(state=_move(None, P.READY), handle=handle, cached=True, ready_at=self.clock())
                    cache_n += 1
                    self._event("info", f"{key}: inputs {st.inputs_hash[:12]} were baked before: "
                                        "checking in the cached result", "vcs_cached", product=k, commit=sha)
                else:
                    entry["handle"] = self.backend.submit(req)
                    bake_n += 1
                    self._event("info", f"{key}: baking inputs {st.inputs_hash[:12]} from {sha[:12]} "
                                        f"({plan.why.get(key, '')})", "vcs_bake", product=k, commit=sha,
                                bake_id=entry["handle"])
            except Exception as e:
                fail_n += 1
                self._fail(key, sha, f"cannot submit: {type(e).__name__}: {e}", req)
                continue
            products[k] = entry
            group["keys"].append(k)
        if group["keys"] or group["removals"]:
            old = self.state["groups"].get(sha)
            if old:
                group["keys"] = sorted(set(old["keys"]) | set(group["keys"]))
                group["removals"] = sorted(set(old["removals"]) | set(group["removals"]))
            self.state["groups"][sha] = group
        self._event("info", f"{self.repo.describe(sha)}: {bake_n} to bake, {cache_n} from cache, "
                            f"{fail_n} failed, {len(plan.removed)} folders to remove"
                            + (" (planned from the tree)" if plan.from_tree else ""),
                    "vcs_planned", commit=sha)

    def _request(self, sha: str, key: ProductKey, st: ProductState) -> BakeRequest:
        zone_dir = self.planner.materialise_tree(st.zone_tree, key.zone) if st.zone_tree else \
            self.planner.materialise(sha, key.zone)
        return BakeRequest(key, st.inputs_hash, sha, zone_dir, self.config.quality, self.config.samples,
                           baker=self.planner.baker)

    def _supersede(self, k: str, by: str, why: str) -> None:
        prev = self.state["products"].pop(k, None)
        if prev is None:
            return
        _move(prev["state"], P.SUPERSEDED)
        g = self.state["groups"].get(prev["source_commit"])
        if g is not None and k in g["keys"]:
            g["keys"].remove(k)
        if prev["state"] == P.BAKING and prev.get("handle"):
            try:
                self.backend.supersede(prev["handle"], by)
            except Exception as e:  # pragma: no cover - best effort
                log.warning(f"cannot supersede {prev['handle']}: {e}", extra={"event": "vcs_supersede_error"})
        self._event("info", f"{k}: bake of {prev['source_commit'][:12]} superseded by {by[:12]} ({why}); "
                            "it is never checked in, finished results stay as cache", "vcs_superseded",
                    product=k, commit=by, bake_id=prev.get("handle"))

    def _fail(self, key: ProductKey, sha: str, message: str, req: BakeRequest | None) -> None:
        k = str(key)
        self._event("error", f"{key} at {sha[:12]} failed: {message}", "vcs_product_failed", product=k, commit=sha)
        rec = {"key": k, "commit": sha, "message": message, "at": self.clock()}
        try:
            rec["bake_id"] = self.backend.report_failure(req, key, sha, message)
        except Exception as e:  # pragma: no cover - status only
            log.warning(f"cannot record the failure of {k}: {e}", extra={"event": "vcs_error"})
        self.state["failures"] = (self.state["failures"] + [rec])[-_KEEP:]

    # ------------------------------------------------------------------ bakes -> results
    def _poll(self) -> None:
        products = self.state["products"]
        ready: list[str] = []
        for k, e in list(products.items()):
            if e["state"] != P.BAKING:
                continue
            st = self.backend.status(e["handle"])
            if st.state == BackendState.RUNNING:
                continue
            if st.state == BackendState.DONE:
                e.update(state=_move(e["state"], P.READY), ready_at=self.clock(), timings=st.timings)
                self._event("info", f"{k}: baked ({e['handle']})", "vcs_baked", product=k, bake_id=e["handle"])
                ready.append(k)
            elif st.state == BackendState.LOST:
                key = ProductKey.parse(k)
                cur = self.planner.zone_products(e["source_commit"], key.zone).get(key)
                if cur is None or not cur.ok:  # gone or invalid at its commit: nothing to bake
                    _move(products.pop(k)["state"], P.SUPERSEDED)
                    continue
                e["state"] = _move(e["state"], P.BAKING)
                e["handle"] = self.backend.submit(self._request(e["source_commit"], key, cur))
                self._event("warning", f"{k}: bake lost ({st.message}): submitted again", "vcs_resubmit", product=k)
            else:
                _move(products.pop(k)["state"], P.FAILED)
                g = self.state["groups"].get(e["source_commit"])
                if g is not None and k in g["keys"]:
                    g["keys"].remove(k)
                self._fail(ProductKey.parse(k), e["source_commit"], f"bake {st.state}: {st.message}", None)
        self._stage(ready)

    def _checkins(self) -> list[dict]:
        done = []
        now = self.clock()
        products = self.state["products"]
        for sha, g in sorted(self.state["groups"].items(), key=lambda kv: kv[1]["created_at"]):
            states = [products[k]["state"] for k in g["keys"] if k in products]
            ready = [k for k in g["keys"] if k in products and products[k]["state"] == P.READY]
            waiting = len(states) - len(ready)
            if waiting:
                oldest = min((products[k].get("ready_at", now) for k in ready), default=now)
                if not ready or now - oldest < self.config.group_wait_s:
                    continue
            rec = self._checkin_group(sha, g, ready)
            if rec is None:
                continue
            done.append(rec)
            for k in ready:
                if k in products:
                    _move(products.pop(k)["state"], P.CHECKED_IN)
            g["keys"] = [k for k in g["keys"] if k not in ready]
            g["removals"] = []
            if not g["keys"]:
                del self.state["groups"][sha]
        return done

    def _stage(self, keys: list[str]) -> None:
        """Products just baked: fetched and written into the repository by the stager, and, for
        those whose commit still has products baking, pushed ahead to the remote
        (:mod:`bakefarm.vcs.staging`), so the check-in sends little more than the commit.  Only a
        head start: whatever fails there, the check-in fetches, writes and pushes them itself."""
        products, items = self.state["products"], []
        for k in keys:
            e = products[k]
            g = self.state["groups"].get(e["source_commit"]) or {}
            ahead = any(products.get(j, {}).get("state") == P.BAKING for j in g.get("keys", ()))
            items.append((k, e["handle"], ahead))
        self.stager.put(items)

    def _fetch_files(self, k: str, handle: str) -> tuple[str, dict[str, bytes]]:
        key = ProductKey.parse(k)
        return key.folder(self.config.baked_dir), self._result_files(key, handle)

    def _result_files(self, key: ProductKey, handle: str) -> dict[str, bytes]:
        """The files a finished bake checks in (the backend's own way when it has one: the farm's
        takes the bytes its assembly just handed off, without a folder)."""
        direct = getattr(self.backend, "result_files", None)
        if direct is not None:
            return direct(handle, key)
        with tempfile.TemporaryDirectory(prefix="bakefarm-vcs-", dir=self._scratch()) as td:
            return package_result(key, self.backend.fetch_result(handle, Path(td) / "result"))

    def _checkin_group(self, sha: str, g: dict, ready: list[str]) -> dict | None:
        products = self.state["products"]
        results: list[ProductResult] = []
        t0 = self.clock()
        staged = self.stager.settle(set(ready))
        g["settle_seconds"] = self.clock() - t0  # waiting for the stager (its push ahead of a product in progress)
        self.stager.forget(set(products) - set(ready))
        waiting = self.stager.held_refs()  # staging refs of products still in flight
        for k in ready:
            e = products[k]
            key = ProductKey.parse(k)
            try:
                hit = staged.get(k)
                if hit is not None and hit.handle == e["handle"]:
                    files = hit.files  # fetched when it was baked (_stage)
                    e.update(staged_s=hit.seconds, pushed_ahead_s=hit.push_seconds)
                else:
                    files = self._result_files(key, e["handle"])
            except (ResultError, OSError, KeyError, ValueError) as ex:
                _move(products.pop(k)["state"], P.FAILED)
                self._fail(key, sha, f"result unusable: {ex}", None)
                continue
            results.append(ProductResult(key, e["inputs_hash"], sha, files, e.get("inputs") or {},
                                         cached=e.get("cached", False)))
        t_fetched = self.clock()
        try:
            out = self.checkin.run(sha, results, g.get("removals", []), keep=waiting)
        except RepoError as ex:
            self._event("error", f"check-in of {sha[:12]} failed: {ex}; retrying later", "vcs_checkin_error",
                        commit=sha)
            return None
        if out.error:
            self._event("error", f"check-in of {sha[:12]} failed: {out.error}; retrying later",
                        "vcs_checkin_error", commit=sha)
            return None
        rec = self._record(sha, g, out, ready, t0, t_fetched)
        return rec

    def _record(self, sha: str, g: dict, out: CheckinOutcome, ready: list[str], t0: float, t_fetched: float) -> dict:
        products = self.state["products"]
        rec = {"commit": out.commit, "source_commit": sha, "head": out.head,
               "products": [str(k) for k in out.committed], "stale": [str(k) for k in out.stale],
               "unchanged": [str(k) for k in out.unchanged], "removed": out.removed,
               "attempts": out.attempts, "rejections": out.rejections, "at": self.clock(),
               "checkin_seconds": out.seconds, "package_seconds": t_fetched - t0, "checkin_parts": out.timings,
               "settle_seconds": g.get("settle_seconds"),
               "detected_at": g.get("detected_at"), "fetched_at": g.get("fetched_at"),
               "plan_seconds": g.get("plan_seconds"), "found_on_branch": out.found_on_branch,
               "bakes": {k: {"handle": products[k].get("handle"), "cached": products[k].get("cached", False),
                             "submitted_at": products[k].get("submitted_at"), "ready_at": products[k].get("ready_at"),
                             "staged_s": products[k].get("staged_s"),
                             "pushed_ahead_s": products[k].get("pushed_ahead_s"),
                             "timings": products[k].get("timings", {})} for k in ready if k in products}}
        self.state["checkins"] = (self.state["checkins"] + [rec])[-_KEEP:]
        if out.commit and out.found_on_branch:
            self._event("info", f"checked in {out.commit[:12]} for {sha[:12]}: "
                                f"{', '.join(rec['products']) or 'no products'}"
                                + (f"; removed {', '.join(out.removed)}" if out.removed else "")
                                + f" (found on {self.config.branch}: its push had landed before it was recorded)",
                        "vcs_checked_in", commit=out.commit)
        elif out.commit:
            self._event("info", f"checked in {out.commit[:12]} on {out.head[:12]} for {sha[:12]}: "
                                f"{', '.join(rec['products']) or 'no products'}"
                                + (f"; removed {', '.join(out.removed)}" if out.removed else "")
                                + (f"; {out.rejections} push rejections" if out.rejections else ""),
                        "vcs_checked_in", commit=out.commit)
        else:
            self._event("info", f"{sha[:12]}: nothing to check in (stale: {', '.join(rec['stale']) or '-'}; "
                                f"unchanged: {', '.join(rec['unchanged']) or '-'})", "vcs_no_checkin", commit=sha)
        return rec

    def _scratch(self) -> str:
        d = Path(self.config.work_dir) / "tmp"
        d.mkdir(parents=True, exist_ok=True)
        return str(d)

    # ------------------------------------------------------------------ helpers for callers
    def idle(self) -> bool:
        snap = self.snapshot()
        return not snap["products"] and not snap["groups"]

    def run_until_idle(self, timeout: float = 120.0, interval: float = 0.1) -> dict:
        """Step (fetching once first) until nothing is in flight (tests, the demo)."""
        t_end = time.monotonic() + timeout
        self.step(fetch=True)
        while not self.idle():
            if time.monotonic() > t_end:
                raise TimeoutError(f"watcher not idle after {timeout} s: {self.snapshot()['products']}")
            time.sleep(interval)
            self.step(fetch=False)
        return self.snapshot()

    def clear_work(self) -> None:  # pragma: no cover - maintenance
        shutil.rmtree(Path(self.config.work_dir) / "tmp", ignore_errors=True)
