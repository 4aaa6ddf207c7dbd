"""Benchmarks (``make bench``), never tests: each module measures against a baseline taken in
the same run and prints ratios. ``python -m bakefarm_tools.bench [NAME ...]`` runs them all or some.

A benchmark module has ``NAME`` and ``run(workdir: Path) -> str`` (Markdown for docs/results.md).
``bakefarm_tools.bench.accuracy`` (``make bench-accuracy``) follows the convention but runs on its own:
it takes many minutes and writes its own reports (docs/results/accuracy*.md).
"""

BENCHMARKS = ("bakefarm_tools.bench.baker", "bakefarm_tools.bench.vcs", "bakefarm_tools.bench.farm",
              "bakefarm_tools.bench.preview")
