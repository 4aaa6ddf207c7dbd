"""What the Python harnesses share: a scratch zone folder around the fuzzed file, and running.

Each harness module defines ``check(data: bytes)``: it feeds the bytes to the parser and lets any
exception other than the parser's documented error escape (that is the bug the fuzzer reports).
``check`` is plain Python, so tests replay the committed corpus through it without atheris
(tests/test_fuzz_corpus.py); ``main`` hands it to atheris for coverage-guided runs.
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

FUZZ = Path(__file__).resolve().parent
FIXTURE = FUZZ / "fixture"
CORPUS = FUZZ / "corpus"

ZONE_TOML = b"""resolution = 16
levels = [1.0, 4.0]
geometry = ["geometry/ground.glb"]

[bounds]
x0 = -1.0
z0 = -1.0
x1 = 2.0
z1 = 2.0
"""


def scratch_zone() -> Path:
    """zones/fz with the tiny GLB under the names the example zone.toml files list, a sky map,
    and a valid zone.toml; removed when the process exits."""
    # fuzz/run.py names a folder it removes afterwards: atheris exits without running atexit
    parent = os.environ.get("BAKEFARM_FUZZ_TMP") or ("/dev/shm" if os.access("/dev/shm", os.W_OK) else None)
    base = Path(tempfile.mkdtemp(prefix="bakefarm-fuzz-", dir=parent))
    atexit.register(shutil.rmtree, base, True)
    zone = base / "zones" / "fz"
    (zone / "geometry").mkdir(parents=True)
    (zone / "lighting").mkdir()
    for name in ("ground", "buildings", "signs", "terrain"):
        shutil.copyfile(FIXTURE / "tiny.glb", zone / "geometry" / f"{name}.glb")
    shutil.copyfile(FIXTURE / "sky.hdr", zone / "lighting" / "sky.hdr")
    (zone / "zone.toml").write_bytes(ZONE_TOML)
    return zone


def main(check, modules: list[str]) -> None:
    """Run ``check`` under atheris, with the parser ``modules`` imported instrumented."""
    import importlib

    import atheris

    with atheris.instrument_imports(include=sorted({m.split(".")[0] for m in modules})):
        for name in modules:
            importlib.import_module(name)
    atheris.Setup(sys.argv, check)
    atheris.Fuzz()
