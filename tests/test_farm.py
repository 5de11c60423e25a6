"""Rendering on a Dask cluster (:mod:`mi_tspenv.render.farm`): a local cluster of 2 workers
gives the serial render's images, survives a worker killed mid-run, and shards run at once."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from mi_tspenv.cli import render_seq, sample_seq  # noqa: E402
from mi_tspenv.frameio import read_frame  # noqa: E402
from mi_tspenv.render.farm import (  # noqa: E402
    FrameNotStored,
    render_farm,
    render_farm_frame,
    runs_of,
)
from mi_tspenv.render.loop import RenderConfig, render_sequence  # noqa: E402
from mi_tspenv.sample_pass import SampleConfig, sample_pass  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENE = str(ROOT / "scenes" / "spheres.xml")
N = 8
FLAGS = ["--scene", SCENE, "--sequence", "flame", "--n-frames", str(N), "--env-res", "32x16",
         "--res", "16x12", "--spp", "2", "--seed", "frame", "--quiet"]


def config(tmp_path: Path, out: str, store: str = "store", **kw) -> RenderConfig:
    base = {"scene": SCENE, "sequence": "flame", "n_frames": N, "env_resolution": (32, 16),
            "resolution": (16, 12), "spp": 2, "seed": "frame", "cache_dir": str(tmp_path / store)}
    return RenderConfig(out=str(tmp_path / out), **{**base, **kw})


def assert_same_frames(a: Path, b: Path, frames) -> None:
    for t in frames:
        ea, eb = (read_frame(d / f"frame_{t:04d}.exr") for d in (a, b))
        assert np.array_equal(ea, eb), f"frame {t}: EXR differs"
        pa, pb = ((d / f"frame_{t:04d}.png").read_bytes() for d in (a, b))
        assert pa == pb, f"frame {t}: PNG differs"
        ja, jb = (json.loads((d / f"frame_{t:04d}.json").read_text()) for d in (a, b))
        assert ja["lights"] == jb["lights"] and ja["total_power"] == jb["total_power"]


@pytest.fixture(scope="module")
def client():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=":0") as cluster, \
            distributed.Client(cluster) as c:
        yield c


def test_two_workers_give_the_serial_images(tmp_path, capsys, client):
    render_sequence(config(tmp_path, "serial"))
    out = tmp_path / "farm"
    assert render_seq.main([*FLAGS, "--scheduler", client.scheduler.address,
                            "--threads-per-worker", "1", "--out", str(out), "--cache-dir",
                            str(tmp_path / "store")]) == 0
    assert f"{N} frames rendered" in capsys.readouterr().out
    assert_same_frames(tmp_path / "serial", out, range(N))
    assert not list(out.glob(".*")), "temporary files left behind"
    assert json.loads((out / "run.json").read_text())["spp"] == 2


def test_frames_run_on_both_workers_and_reruns_skip(tmp_path, client):
    seen = []
    res = render_farm(config(tmp_path, "farm"), client=client,
                      progress=lambda done, total, info: seen.append((done, total)))
    assert res["rendered"] == N and len(res["workers"]) == 2
    assert res["sample"]["written"] == N  # the sample pass ran first, in this process
    assert seen[0] == (0, N) and seen[-1] == (N, N) and len(seen) == N + 1
    again = render_farm(config(tmp_path, "farm"), client=client)
    assert (again["rendered"], again["skipped"], again["sample"]["computed"]) == (0, N, 0)


def test_a_task_reads_the_store_only(tmp_path):
    sample_pass(SampleConfig("flame", env_resolution=(32, 16), n_frames=N, stop=2,
                             store=str(tmp_path / "store")))
    with pytest.raises(FrameNotStored, match="frame 5"):
        render_farm_frame(config(tmp_path, "o"), 5)


@pytest.mark.parametrize("flags, needle", [
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers"),
    (["--workers", "0"], "--workers"),
    (["--threads-per-worker", "2"], "--threads-per-worker"),
    (["--workers", "1", "--cache-dir", "none"], "cache-dir"),
])
def test_bad_farm_flags_exit_2(tmp_path, capsys, flags, needle):
    assert render_seq.main([*FLAGS, "--out", str(tmp_path / "o"), "--cache-dir",
                            str(tmp_path / "s"), *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err


def test_shards_at_once_into_one_folder_and_store(tmp_path):
    store = str(tmp_path / "store")
    assert sample_seq.main(["--sequence", "flame", "--n-frames", str(N), "--env-res", "32x16",
                            "--cache-dir", store, "--quiet"]) == 0
    render_sequence(config(tmp_path, "serial"))
    out = tmp_path / "shards"
    cmd = [sys.executable, str(ROOT / "scripts" / "render_seq.py"), *FLAGS, "--out", str(out),
           "--cache-dir", store]
    procs = [subprocess.Popen([*cmd, "--frames", f"{a}:{b}"], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for a, b in ((0, 4), (4, N))]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    assert_same_frames(tmp_path / "serial", out, range(N))
    for t in range(N):
        assert json.loads((out / f"frame_{t:04d}.json").read_text())["from_cache"] is True


def test_a_worker_killed_mid_run_loses_nothing(tmp_path, client):
    kw = {"resolution": (64, 48), "spp": 8}
    render_sequence(config(tmp_path, "serial", **kw))
    sample_pass(SampleConfig("flame", env_resolution=(32, 16), n_frames=N,
                             store=str(tmp_path / "store")))
    pids = client.run(os.getpid)
    result: dict = {}
    thread = threading.Thread(target=lambda: result.update(
        render_farm(config(tmp_path, "farm", **kw), client=client)))
    thread.start()
    killed = None
    end = time.monotonic() + 120
    while killed is None and thread.is_alive() and time.monotonic() < end:
        busy = {a: ks for a, ks in client.processing().items() if ks}
        if busy and any((tmp_path / "farm").glob("frame_*.json")):
            addr = sorted(busy)[0]
            killed = pids[addr]
            os.kill(killed, signal.SIGKILL)  # its frame is in flight
        time.sleep(0.01)
    thread.join(timeout=300)
    assert killed is not None, "the run ended before a worker could be killed"
    assert result["rendered"] + result["skipped"] == N
    assert killed not in client.run(os.getpid).values()  # the nanny started a new worker
    assert_same_frames(tmp_path / "serial", tmp_path / "farm", range(N))
    assert not list((tmp_path / "farm").glob(".*")), "the killed worker's litter is left"


def test_tasks_are_runs_of_frames_longest_first():
    runs = runs_of(list(range(24)), 2)
    assert [len(r) for r in runs] == [6, 5, 4, 3, 2, 1, 1, 1, 1]
    assert [t for r in runs for t in r] == list(range(24))
    assert runs_of([5], 4) == [[5]] and runs_of([], 2) == []
    assert [len(r) for r in runs_of(list(range(100)), 1)][:3] == [16, 16, 16]  # at most 16


def test_the_farm_benchmark_runs_small(tmp_path):
    """Also the path of ``--workers N``: a local cluster started and stopped."""
    from mi_tspenv.studies.farm_bench import farm_benchmark, format_table

    bench = farm_benchmark(frames=3, resolution=(16, 12), spp=1, env_resolution=(32, 16),
                           workers=(2,), work_dir=tmp_path)
    assert [r.workers for r in bench.runs] == [0, 2]
    assert all(r.identical and len(r.task_ms) == 3 and r.render_s > 0 for r in bench.runs)
    d = bench.to_dict()
    assert d["median_render_s"]["2"] == bench.runs[1].render_s and "speedup_vs_1" not in d
    assert "| 2 workers | 1 |" in format_table(bench)
