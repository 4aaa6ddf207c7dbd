"""bakefarm's scheduler service (FastAPI): ``create_app(Settings(...))``; ``bakefarm serve`` runs it."""

from .app import create_app
from .settings import Settings

__all__ = ["create_app", "Settings"]
