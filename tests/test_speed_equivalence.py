"""Speed work must not change results: ``tsp`` gives, bit for bit, the strata, ids and lights
recorded in ``tests/data/tsp_digests.json`` (see ``tests/tsp_reference.py``)."""

from __future__ import annotations

import pytest
from tsp_reference import CASES, digests, machine_key, stored_for


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CASES))
def test_tsp_results_equal_the_reference(name):
    ref = stored_for(machine_key())
    if ref is None:
        pytest.skip("no digests of this numpy and CPU (SIMD math differs in the last bit)")
    cur = digests([name])
    assert len(cur[name]) == len(ref[name])
    for t, (a, b) in enumerate(zip(cur[name], ref[name], strict=True)):
        assert a == b, f"{name} frame {t}: {sorted(k for k in a if a[k] != b[k])} differ"


def test_another_machine_may_differ_only_in_the_lights_floats():
    """``--add-machine``'s check: a machine's set is the same code's when only the lights'
    floats differ; any integer digest (strata, ids, counts) or a missing frame is a change."""
    from tsp_reference import ROUNDED, differences

    frame = {"n_strata": 3, "strata": "aa", "ids": "bb", "directions": "cc", "power": "dd"}
    ref = {"seq": [frame, dict(frame)]}
    rounded = {"seq": [frame, dict(frame, directions="ee", power="ff")]}
    assert differences(rounded, ref, ROUNDED) == []
    assert differences(rounded, ref) == ["seq frame 1: directions, power"]
    other = {"seq": [frame, dict(frame, strata="zz", directions="ee")]}
    assert differences(other, ref, ROUNDED) == ["seq frame 1: strata"]
    assert differences({"seq": [frame]}, ref, ROUNDED) == ["seq: no stored digests of its 1 frames"]
