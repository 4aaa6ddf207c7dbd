"""bakefarm's scheduler service (FastAPI): ``create_app(Settings(...))``; ``bakefarm serve`` runs it.

The names are imported on first use: every ``bakefarm`` command loads this package (its
``bakefarm.commands`` entry point registers ``serve`` and ``artist``), and importing the app
(FastAPI, the routers, the queue) costs most of a second that ``bakefarm preview`` should not pay.
"""

from __future__ import annotations

__all__ = ["create_app", "Settings"]


def __getattr__(name: str):
    if name == "create_app":
        from .app import create_app

        return create_app
    if name == "Settings":
        from .settings import Settings

        return Settings
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
