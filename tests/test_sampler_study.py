"""The sampler study's modes (tracked, untracked, the paper read literally) and its table."""

from __future__ import annotations

import mi_tspenv
from mi_tspenv.studies import sampler_study


def test_modes_and_mapped_groups():
    m = sampler_study.modes()
    assert m["tracked"] == {} and m["untracked"] == {"track_splits": False}
    assert m["paper"]  # a preset or the switches it stands for
    seq = mi_tspenv.load_sequence("flame", (64, 32), n_frames=4)
    result = {"n_frames": 4, "modes": m, "runs": []}
    for mode, params in m.items():
        row = sampler_study.run_sequence(seq, **params)
        assert row["groups_median"] is not None and row["mapped_median"] is not None
        assert 0 <= row["mapped_median"] <= max(row["groups_median"], 0)
        result["runs"].append({"sequence": "flame", "mode": mode, **row})
    md = sampler_study.markdown(result, "cmd")
    assert md.count("| flame | 64x32 |") == 3 and " of " in md and "| paper |" in md


def test_cli_data_folder_without_maps(tmp_path):
    from mi_tspenv.cli.sampler_study import main

    out = tmp_path / "out"
    assert main(["--frames", "2", "--res", "64x32", "--data", str(tmp_path), "--out",
                 str(out)]) == 0
    md = (out / "SAMPLER.md").read_text()
    assert md.count("| 64x32 |") == 9 and "turntable" not in md  # 3 sequences x 3 modes
