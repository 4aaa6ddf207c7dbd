"""The layout the farm ships: a small runtime apart from its tools (issue 10).

- No runtime module (the ``bakefarm`` core package and the ``bakefarm_service`` service) is over
  600 lines: one concept a file.  ``OVER_600`` names the exceptions still waiting for a split; the
  test fails as well when one of them has been split, so the list only ever shrinks.
- Every tool (``bakefarm_tools``) can be run by a command written in README.md or docs/: each
  runnable module as ``python -m <module>``, each command it adds to ``bakefarm`` as
  ``bakefarm <command>``.

(That the runtime never imports the tools is the import contract in .importlinter, ``make lint-imports``.)
"""

from __future__ import annotations

import re
from importlib.metadata import entry_points
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RUNTIME = (REPO / "scheduler" / "bakefarm", REPO / "services" / "bakefarm_service")
TOOLS = REPO / "tools" / "bakefarm_tools"
MAX_LINES = 600
OVER_600: dict[str, str] = {}  # "scheduler/bakefarm/x.py": "why it waits"; empty since issue 10


def _lines(path: Path) -> int:
    return path.read_bytes().count(b"\n")


def test_no_runtime_module_is_over_600_lines():
    sizes = {p.relative_to(REPO).as_posix(): _lines(p) for root in RUNTIME for p in sorted(root.rglob("*.py"))}
    assert len(sizes) > 50, sizes  # both packages were found
    offenders = {p: n for p, n in sizes.items() if n > MAX_LINES and p not in OVER_600}
    assert not offenders, f"runtime modules over {MAX_LINES} lines (split them by concept): {offenders}"
    split = [p for p in OVER_600 if sizes.get(p, 0) <= MAX_LINES]
    assert not split, f"remove from OVER_600, they are {MAX_LINES} lines or fewer now: {split}"


def _documented() -> str:
    docs = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]
    return "\n".join(p.read_text(encoding="utf-8") for p in docs)


def _runnable_tools() -> list[str]:
    """Modules of bakefarm_tools that ``python -m`` runs: a package's __main__.py, or a module with
    a ``__main__`` block."""
    out = []
    for p in sorted(TOOLS.rglob("*.py")):
        rel = p.relative_to(TOOLS.parent).with_suffix("")
        if p.name == "__main__.py":
            out.append(".".join(rel.parent.parts))
        elif 'if __name__ == "__main__":' in p.read_text(encoding="utf-8"):
            out.append(".".join(rel.parts))
    return out


def test_every_tool_has_a_documented_command():
    docs = _documented()
    runnable = _runnable_tools()
    assert "bakefarm_tools.demo" in runnable and "bakefarm_tools.bench" in runnable, runnable
    missing = [m for m in runnable if not re.search(rf"python -m {re.escape(m)}(?![\w.])", docs)]
    assert not missing, f"tools with no `python -m MODULE` in README.md or docs/: {missing}"
    commands = [ep.name for ep in entry_points(group="bakefarm.commands") if ep.value.startswith("bakefarm_tools")]
    assert "examples" in commands, commands  # tools/pyproject.toml registers `bakefarm examples`
    undocumented = [c for c in commands if f"bakefarm {c}" not in docs]
    assert not undocumented, f"bakefarm commands from bakefarm_tools not in README.md or docs/: {undocumented}"


def _package_of(path: Path) -> tuple[Path, str]:
    """(the folder on sys.path, the dotted package of ``path``'s module)."""
    parts = [path.parent.name]
    root = path.parent.parent
    while (root / "__init__.py").is_file():
        parts.insert(0, root.name)
        root = root.parent
    return root, ".".join(parts)


def test_every_relative_import_names_a_module_that_exists():
    """Relative imports inside functions (the lazy ones of the tools and commands) fail only when
    their function runs: ``bench vcs`` and ``bench farm`` imported ``..vcs.demo`` and ``..queue``
    long after the tools had moved out of the core.  Every ``from .x import`` and ``from ..x
    import`` of the three packages must resolve to a module or package file."""
    import ast

    missing = []
    for root in (*RUNTIME, TOOLS):
        for path in sorted(root.rglob("*.py")):
            base, package = _package_of(path)
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if not isinstance(node, ast.ImportFrom) or node.level == 0:
                    continue
                pkg = package.split(".")
                if node.level > 1:
                    pkg = pkg[:-(node.level - 1)]
                target = base.joinpath(*pkg, *(node.module.split(".") if node.module else []))
                found = target.with_suffix(".py").is_file() or (target / "__init__.py").is_file()
                if not found:
                    missing.append(f"{path.relative_to(REPO)}:{node.lineno}: from {'.' * node.level}"
                                   f"{node.module or ''} import ...")
    assert not missing, "relative imports of modules that do not exist:\n" + "\n".join(missing)
