"""Shared paths and helpers of the deploy/ tests: where the deploy files are, the tools that
check them (all installed by `make setup`: docker-compose from Debian, the rest from the
scheduler's test extras), and the names of the settings the code really reads."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DEPLOY = REPO / "deploy"
COMPOSE = REPO / "docker-compose.yml"
COMPOSE_ENV = DEPLOY / "compose.env.example"
K8S = DEPLOY / "k8s"
VENV_BIN = Path(sys.executable).parent


def tool(name: str) -> str:
    """A checker's executable: the virtualenv's own first (pip-installed), then PATH. Missing is a
    failure, not a skip: `make setup` installs every one of them."""
    path = VENV_BIN / name
    if path.exists():
        return str(path)
    found = shutil.which(name)
    if found is None:
        pytest.fail(f"{name} is not installed (make setup installs it: Makefile APT_PACKAGES / scheduler test extras)")
    return found


def run(
    args: list[str], cwd: Path = REPO, timeout: float = 120, env: dict | None = None
) -> subprocess.CompletedProcess:
    return subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)


def settings_read_by_code() -> set[str]:
    """Every BAKEFARM_* environment variable some runtime code reads: the scheduler's Settings
    fields (pydantic-settings, prefix BAKEFARM_), the watcher's BAKEFARM_VCS_* names
    (VcsConfig.from_env) and any name spelled out in the runtime sources, the C++ worker and the
    images' entrypoints included."""
    from bakefarm_service.settings import Settings

    names = {f"BAKEFARM_{field.upper()}" for field in Settings.model_fields}
    sources = [
        *(REPO / "scheduler/bakefarm").rglob("*.py"),
        *(REPO / "services/bakefarm_service").rglob("*.py"),
        *(REPO / "baker-worker/src").rglob("*.cpp"),
        *DEPLOY.rglob("*.sh"),
    ]
    spelled = re.compile(r"BAKEFARM_[A-Z0-9_]+")
    for path in sources:
        names.update(spelled.findall(path.read_text(errors="replace")))
    # the watcher builds BAKEFARM_VCS_<NAME> from the conversion table of VcsConfig.from_env
    import inspect

    from bakefarm.vcs.config import VcsConfig

    table = inspect.getsource(VcsConfig.from_env)
    names.update(f"BAKEFARM_VCS_{key.upper()}" for key in re.findall(r'"(\w+)": (?:str|int|float)\b', table))
    return names
