"""Speed work must not change results: ``tsp`` gives, bit for bit, the strata, ids and lights
recorded in ``tests/data/tsp_digests.json`` (see ``tests/tsp_reference.py``)."""

from __future__ import annotations

import json

import pytest
from tsp_reference import CASES, DIGESTS, digests, machine_key


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CASES))
def test_tsp_results_equal_the_reference(name):
    ref = json.loads(DIGESTS.read_text())
    if ref.get("_machine", machine_key()) != machine_key():
        pytest.skip("digests made with another numpy or CPU (SIMD math differs in the last bit)")
    cur = digests([name])
    assert len(cur[name]) == len(ref[name])
    for t, (a, b) in enumerate(zip(cur[name], ref[name], strict=True)):
        assert a == b, f"{name} frame {t}: {sorted(k for k in a if a[k] != b[k])} differ"
