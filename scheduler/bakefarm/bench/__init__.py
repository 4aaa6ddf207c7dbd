"""Benchmarks (``make bench``), never tests: each module measures against a baseline taken in
the same run and prints ratios. ``python -m bakefarm.bench [NAME ...]`` runs them all or some.

A benchmark module has ``NAME`` and ``run(workdir: Path) -> str`` (Markdown for docs/results.md).
"""

BENCHMARKS = ("bakefarm.bench.baker", "bakefarm.bench.vcs", "bakefarm.bench.farm")
