"""The FastAPI app: ``create_app(settings)``.  One process owns the queue (the database is
the truth: a restarted scheduler resumes from it)."""

from __future__ import annotations

import asyncio
from concurrent.futures import ThreadPoolExecutor
from contextlib import asynccontextmanager

from fastapi import FastAPI

from bakefarm import __version__
from bakefarm.farm.assemble import Assembler
from bakefarm.queue.db import make_engine, migrate
from bakefarm.queue.machine import Farm, FarmConfig
from bakefarm.store import StoreUnavailable, open_store

from .commits import router as commits_router
from .events import EventHub
from .events import router as events_router
from .history import router as history_router
from .history import start_history
from .hotpath import HotPaths
from .levelpreview import router as level_preview_router
from .logs import log, setup_logging
from .metrics import FarmMetrics
from .problems import document_problems, install_handlers
from .routers import bakes, blobs, health, metrics, workers
from .routers import vcs as vcs_router
from .routers.common import store_unavailable_handler
from .settings import Settings
from .state import FarmState, Notifier
from .viewer import router as viewer_router
from .web import install_web

__all__ = ["create_app", "TITLE"]

TITLE = "bakefarm scheduler"
_RENAME = {"message": "detail", "name": "worker_name"}  # LogRecord attributes
_EVENT_LEVEL = {"requeued": "warning", "failed": "error", "bake_failed": "error", "worker_blocklisted": "warning"}


def _log_event(kind: str, fields: dict) -> None:
    level = _EVENT_LEVEL.get(kind, "info")
    msg = kind.replace("_", " ")
    extra = {_RENAME.get(k, k): v for k, v in fields.items() if k != "job"}
    getattr(log, level)(msg, extra={"event": kind, **extra})


def create_app(settings: Settings | None = None, *, start_background: bool = True, vcs=None) -> FastAPI:
    """The app; ``settings`` defaults to the environment (``BAKEFARM_*``).  ``vcs`` (a
    :class:`bakefarm.vcs.VcsConfig`, else ``BAKEFARM_VCS_REPO``) starts the repository watcher."""

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        s = app.state.settings
        setup_logging(s.log_level)
        engine = make_engine(s.database_url)
        revision = migrate(engine)
        store = open_store(s.store_spec)
        loop = asyncio.get_running_loop()
        # SQLite takes one writer at a time: its calls run on the event loop (FarmState.run).
        workers_n = 1 if engine.url.get_backend_name() == "sqlite" else 8
        notifier = Notifier(loop, probes=workers_n)
        cfg = FarmConfig(lease_seconds=s.lease_seconds, heartbeat_interval_s=s.heartbeat_interval_s,
                         max_attempts=s.max_attempts, blocklist_after=s.blocklist_after,
                         artist_priority=s.artist_priority, commit_priority=s.commit_priority)
        farm = Farm(engine, cfg, on_queued=notifier.notify)
        m = FarmMetrics(farm)
        hub = app.state.events = EventHub(loop)  # GET /api/v1/events (events.py)

        def on_event(kind, fields):
            m.on_event(kind, fields)
            _log_event(kind, fields)
            hub.publish(kind, fields)

        farm.on_event = on_event
        # the leases workers held while no scheduler ran are not their fault (docs/farm.md)
        farm.grace_leases("the scheduler started", sweep_period=s.expiry_check_s if start_background else None)
        st = FarmState(settings=s, farm=farm, store=store, metrics=m,
                       executor=ThreadPoolExecutor(workers_n, thread_name_prefix="bakefarm-db"),
                       notifier=notifier, revision=revision, inline=workers_n == 1)
        app.state.farm = st
        if start_background:
            def start_assembler() -> Assembler:
                a = Assembler(farm, store, s.zones_path, s.results_path, retry_s=s.assembly_retry_s,
                              retry_max_s=s.assembly_retry_max_s)
                a.start()
                return a

            async def expiry_loop():
                while True:
                    await asyncio.sleep(s.expiry_check_s)
                    try:
                        await st.run(farm.sweep, s.expiry_check_s)
                    except Exception:  # pragma: no cover - keep checking
                        log.exception("lease expiry check failed", extra={"event": "expiry_error"})

            st.tasks.append(asyncio.create_task(expiry_loop()))
            start_history(app, st)  # the Farm page's last hour (history.py)
            from .leader import start_leadership
            from .vcswatch import start_watcher

            # the assembler and the watcher run in one scheduler per database at a time (leader.py)
            app.state.leader = start_leadership(app, st, start_assembler,
                                                lambda: start_watcher(app, st, app.state.vcs_config))
        log.info("scheduler started", extra={"event": "started",
                                             "url": str(engine.url.render_as_string(hide_password=True)),
                                             "path": str(s.results_path)})
        try:
            yield
        finally:
            hub.close()
            for t in st.tasks:
                t.cancel()
            if getattr(app.state, "leader", None) is not None:  # stops the assembler and the watcher
                await asyncio.get_running_loop().run_in_executor(None, app.state.leader.stop)
            if getattr(app.state, "vcs", None) is not None:
                await asyncio.get_running_loop().run_in_executor(None, app.state.vcs.stop)
            if st.assembler is not None:
                await asyncio.get_running_loop().run_in_executor(None, st.assembler.stop)
            st.executor.shutdown(wait=True)
            engine.dispose()

    app = FastAPI(title=TITLE, version=__version__, lifespan=lifespan, redirect_slashes=False,
                  description="The bake farm's scheduler: worker protocol (docs/protocol.md), bakes, blobs.")
    app.state.settings = settings if settings is not None else Settings()
    app.state.vcs_config = vcs
    app.state.vcs = None

    install_handlers(app)  # every error is an RFC 9457 problem (problems.py)
    app.add_exception_handler(StoreUnavailable, store_unavailable_handler)  # 507: full / read-only store
    app.add_middleware(HotPaths)  # lease, heartbeat, upload without FastAPI's per-request machinery (hotpath.py)
    for r in (workers.router, bakes.router, blobs.router, health.router, metrics.router, vcs_router.router,
              events_router, viewer_router, commits_router, history_router,
              level_preview_router):
        app.include_router(r)

    install_web(app)  # the dashboard at / (web.py)

    def openapi() -> dict:
        if app.openapi_schema is None:
            app.openapi_schema = document_problems(FastAPI.openapi(app))
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
    return app
