"""``python -m bakefarm_service.openapi [OUT]``: write services/openapi.yaml from the app."""

from __future__ import annotations

import sys
from pathlib import Path

import yaml

from .app import create_app
from .settings import Settings

OPENAPI_YAML = Path(__file__).resolve().parents[1] / "openapi.yaml"


def document() -> dict:
    app = create_app(Settings(worker_token="x" * 16, submit_token="y" * 16))
    return app.openapi()


def render(doc: dict) -> str:
    return ("# Generated from the app by `python -m bakefarm_service.openapi` (a test checks it matches).\n"
            + yaml.safe_dump(doc, sort_keys=False, allow_unicode=True, width=100))


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0]) if args else OPENAPI_YAML
    out.write_text(render(document()), encoding="utf-8")
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
