"""Litter of writers killed mid-write (:meth:`mi_tspenv.runfolder.RunFolder.clean_litter`,
:meth:`mi_tspenv.store.LightStore.clean_litter`): the next run into the folder, or the store's
next prune, removes the temporary files of gone writers, and nothing else."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from mi_tspenv.fileio import writer_tag
from mi_tspenv.render.loop import RenderConfig, render_sequence

ROOT = Path(__file__).resolve().parents[1]
#: A writer that stops inside an atomic write (its temporary file written, not renamed).
WRITER = """
import sys, time
from mi_tspenv.fileio import atomic_path
with atomic_path(sys.argv[1], suffix=sys.argv[2]) as tmp:
    open(tmp, "wb").write(b"half a frame")
    print(tmp, flush=True)
    time.sleep(600)
"""


def _writer(target: Path, suffix: str) -> tuple[subprocess.Popen, Path]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-c", WRITER, str(target), suffix], env=env,
                         stdout=subprocess.PIPE, text=True)
    return p, Path(p.stdout.readline().strip())


def test_the_next_run_removes_what_killed_writers_left_and_nothing_else(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    killed, killed_tmp = _writer(out / "frame_0001.exr", ".exr")
    alive, alive_tmp = _writer(out / "frame_0002.png", ".tmp")
    killed.send_signal(signal.SIGKILL)
    killed.wait()
    assert killed_tmp.name.startswith(f".frame_0001.exr.{writer_tag().split('-')[0]}-")
    foreign_new = out / ".frame_0003.json.otherhost-77.abcd1234.tmp"
    foreign_old = out / ".frame_0000.json.otherhost-77.abcd1234.tmp"
    user = [out / ".frame_0001.exr.notes", out / "frame_0001.exr.x-1.abcd1234.tmp",
            out / ".frame_0001.exr.bak", out / ".mine.exr.otherhost-1.abcd1234.tmp",
            out / f".notes.txt.{writer_tag().split('-')[0]}-{killed.pid}.abcd1234.tmp"]
    for f in [foreign_new, foreign_old, *user]:
        f.write_bytes(b"x")
    hour_ago = time.time() - 2 * 3600
    os.utime(foreign_old, (hour_ago, hour_ago))
    cfg = RenderConfig(scene=str(ROOT / "scenes" / "spheres.xml"), out=str(out),
                       sequence="flame", n_frames=3, env_resolution=(32, 16),
                       resolution=(8, 6), spp=1, cache_dir=str(tmp_path / "store"))
    try:
        assert render_sequence(cfg)["rendered"] == 3
        assert not killed_tmp.exists() and not foreign_old.exists()  # litter: gone
        assert alive_tmp.exists() and foreign_new.exists()  # writes in flight: kept
        assert all(f.exists() for f in user)  # not the run's temporary files: kept
    finally:
        alive.send_signal(signal.SIGKILL)
        alive.wait()
    assert render_sequence(cfg)["skipped"] == 3  # the next run: the second writer is gone too
    assert not alive_tmp.exists() and foreign_new.exists()


def test_the_store_prune_removes_what_killed_writers_left(tmp_path):
    from mi_tspenv.store import LightStore

    store = LightStore(tmp_path / "store")
    key = "0123456789abcdef0123456789abcdef"
    killed, killed_tmp = _writer(store.entry_path(key), ".tmp")
    alive, alive_tmp = _writer(store.checkpoint_path(key), ".tmp")
    killed.send_signal(signal.SIGKILL)
    killed.wait()
    host = writer_tag().split("-")[0]
    user = store.root / "lights" / "01" / f".notes.npz.{host}-{killed.pid}.abcd1234.tmp"
    user.write_bytes(b"x")  # the dead writer's tag, but not a name the store writes
    try:
        assert killed_tmp.exists() and store.prune() == 0
        assert not killed_tmp.exists() and alive_tmp.exists() and user.exists()
    finally:
        alive.send_signal(signal.SIGKILL)
        alive.wait()
    assert store.clean_litter() == 1 and not alive_tmp.exists() and user.exists()
