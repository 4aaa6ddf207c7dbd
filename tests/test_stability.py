"""Stability where methods fail (bakefarm_tools.reference.stability): each case bakes a small generated
scene with the real worker and states a measured number and its pass bound; every output is
checked for NaN and Inf. The same numbers are in docs/results/accuracy.md (make bench-accuracy)."""

from __future__ import annotations

import pytest

from bakefarm_tools.reference import stability


@pytest.mark.parametrize("case", stability.CASES, ids=[c.__name__ for c in stability.CASES])
def test_stability(case, worker, tmp_path):
    r = case(worker, tmp_path)
    print(f"\n{r.name}: {r.what} = {r.measured:.4g}; bound {r.bound}; {r.details}")
    assert r.passed, f"{r.name}: {r.what} = {r.measured:.4g}, bound {r.bound}; {r.details}"
