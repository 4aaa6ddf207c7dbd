"""The asset-repository watcher inside the scheduler (bakefarm.vcs).

Started by the app when a repository is configured -- ``create_app(settings, vcs=VcsConfig)``
or ``BAKEFARM_VCS_REPO`` (+ ``BAKEFARM_VCS_*``, see :meth:`bakefarm.vcs.config.VcsConfig.from_env`)
-- with mirror, state and scratch space under ``<data_dir>/vcs``.  It bakes through this
scheduler's queue (:class:`bakefarm.vcs.backend.FarmBackend`) and wakes up whenever a bake
ends, so a check-in follows the last job's assembly at once.
"""

from __future__ import annotations

from bakefarm.vcs.backend import FarmBackend
from bakefarm.vcs.config import VcsConfig
from bakefarm.vcs.watcher import Watcher

from .logs import log

__all__ = ["start_watcher", "stop_watcher"]

_WAKE_ON = ("bake_done", "bake_failed", "bake_cancelled")


def start_watcher(app, st, config: VcsConfig | None = None) -> Watcher | None:
    s = st.settings
    config = config or VcsConfig.from_env(s.data_dir)
    if config is None:
        return None
    backend = FarmBackend(st.farm, st.store, s.zones_path)
    watcher = Watcher(config, backend)
    inner = st.farm.on_event

    def on_event(kind, fields):
        inner(kind, fields)
        if kind in _WAKE_ON:
            watcher.kick()

    st.farm.on_event = on_event
    watcher.start()
    log.info(f"watching {config.display_repo} branch {config.branch} every {config.poll_interval_s:g} s",
             extra={"event": "vcs_started", "url": config.display_repo})
    return watcher


def stop_watcher(watcher: Watcher | None) -> None:
    if watcher is not None:
        watcher.stop()
