"""The package as a user gets it: a wheel installed in a fresh virtual environment, used from
another folder (console command, ``python -m``, the shipped scenes, the start-up hook)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: What a wheel is built from (a copy, so the build leaves nothing in the checkout).
SOURCES = ("mi_tspenv", "scenes", "pyproject.toml", "setup.py", "MANIFEST.in", "README.md",
           "LICENSE", "_mi_tspenv_startup.py", "mi_tspenv_startup.pth")
CLI_MODULES = ("render_seq", "sample_seq", "evaluate", "dashboard", "experiment", "bench",
               "stability", "sampler_study", "cache", "flicker")


def _env() -> dict[str, str]:
    """The environment of a user's shell: no PYTHONPATH to this checkout, no Dr.Jit setting."""
    return {k: v for k, v in os.environ.items()
            if k not in ("PYTHONPATH", "DRJIT_LIBLLVM_PATH", "MI_TSPENV_NO_STARTUP")}


@pytest.mark.parametrize("module", CLI_MODULES)
def test_every_cli_module_runs_as_python_m(module):
    proc = subprocess.run([sys.executable, "-m", f"mi_tspenv.cli.{module}", "--help"],
                          capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.startswith("usage:")


def test_python_m_mi_tspenv_dispatches(capsys):
    from mi_tspenv.__main__ import COMMANDS, main

    assert set(COMMANDS) >= {"render", "sample", "evaluate", "dashboard", "experiment", "bench",
                             "stability"}
    assert main([]) == 2
    assert "commands:" in capsys.readouterr().err
    assert main(["--help"]) == 0
    assert "render" in capsys.readouterr().out
    assert main(["nosuch"]) == 2
    assert "unknown command 'nosuch'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:  # argparse of the command itself
        main(["stability", "--help"])
    assert e.value.code == 0
    assert "--methods" in capsys.readouterr().out


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("src")
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(path, src / name)
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                           "--no-build-isolation", "--no-index", "-w", str(out), str(src)],
                          capture_output=True, text=True, timeout=600, env=_env())
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    (whl,) = out.glob("mi_tspenv-*.whl")
    return whl


def test_wheel_contents(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {"mi_tspenv_startup.pth", "_mi_tspenv_startup.py", "mi_tspenv/__main__.py",
            "mi_tspenv/scenes/grace_flame.xml", "mi_tspenv/scenes/spheres.xml",
            "mi_tspenv/scenes/reading_room.xml", "mi_tspenv/scenes/cylinder.ply",
            "mi_tspenv/scenes/sphere.ply"} <= names
    dist = next(n.split("/")[0] for n in names if n.endswith(".dist-info/METADATA"))
    assert any(n.startswith(f"{dist}/") and n.endswith("LICENSE") for n in names)
    entry_points = zipfile.ZipFile(wheel).read(f"{dist}/entry_points.txt").decode()
    assert "mi-tspenv = mi_tspenv.__main__:main" in entry_points


@pytest.mark.slow
def test_wheel_in_a_fresh_venv_renders_the_demo_scene_from_any_folder(wheel, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True,
                   timeout=120)
    python = venv / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; "
                                "print(sysconfig.get_paths()['purelib'])"], check=True,
                               capture_output=True, text=True).stdout.strip())
    # the dependencies: this environment's (a path line; its own .pth files are not run)
    (site / "aaa_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    proc = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install",
                           "--no-deps", "--no-index", str(wheel)], capture_output=True,
                          text=True, timeout=300, env=_env())
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (site / "mi_tspenv_startup.pth").is_file()
    work = tmp_path / "elsewhere"
    work.mkdir()
    run = {"cwd": work, "env": _env(), "capture_output": True, "text": True, "timeout": 600}
    probe = subprocess.run([str(python), "-c", "import os, mi_tspenv; "
                            "print(os.environ.get('DRJIT_LIBLLVM_PATH')); "
                            "print(mi_tspenv.__file__)"], **run)
    assert probe.returncode == 0, probe.stderr[-2000:]
    # the installed copy is imported, not the checkout (the libLLVM line may name a folder
    # inside the checkout: CI's venv lives there)
    llvm_line, file_line = probe.stdout.splitlines()[-2:]
    assert llvm_line.endswith(".so") or ".so." in llvm_line, probe.stdout
    assert file_line.startswith(str(site)) and not file_line.startswith(str(ROOT)), file_line
    proc = subprocess.run([str(venv / "bin" / "mi-tspenv"), "render", "--sequence", "tiny",
                           "--frames", "0:2", "--res", "16x16", "--spp", "1", "--out", "demo",
                           "--quiet"], **run)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (work / "demo" / "frame_0000.exr").is_file()
    assert (work / "demo" / "frame_0001.exr").is_file()
    proc = subprocess.run([str(python), "-m", "mi_tspenv", "--help"], **run)
    assert proc.returncode == 0 and "render" in proc.stdout
