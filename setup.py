"""Build hooks (the project itself is described in pyproject.toml).

- ``mi_tspenv_startup.pth`` must sit at the root of site-packages, which pyproject.toml cannot
  express: ``build_py`` copies it there, into ``build_lib`` for a wheel and into the editable
  wheel's root (the ``install`` command's ``install_lib``) for ``pip install -e``. See
  ``_mi_tspenv_startup.py`` for what it does.
- The scenes (``scenes/*.xml`` and the meshes they use, ``scenes/*.ply``) go into a wheel as
  ``mi_tspenv/scenes/`` (package data, found by :func:`mi_tspenv.resources.scenes_dir`); an
  editable install reads the checkout's.
"""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
PTH = "mi_tspenv_startup.pth"


class BuildPyWithPthAndScenes(build_py):
    """``build_py`` that also puts :data:`PTH` at the root of the wheel and the scenes into
    the package."""

    def run(self) -> None:
        super().run()
        if self.editable_mode:
            root = self.get_finalized_command("install").install_lib
        else:
            root = self.build_lib
            scenes = Path(self.build_lib, "mi_tspenv", "scenes")
            self.mkpath(str(scenes))
            for file in sorted([*ROOT.glob("scenes/*.xml"), *ROOT.glob("scenes/*.ply")]):
                self.copy_file(str(file), str(scenes / file.name), preserve_mode=0)
        self.copy_file(str(ROOT / PTH), str(Path(root, PTH)), preserve_mode=0)


setup(cmdclass={"build_py": BuildPyWithPthAndScenes})
