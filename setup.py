"""Build hook (the project is described in pyproject.toml): install ``mi_tspenv_startup.pth``.

A ``.pth`` file must sit at the root of site-packages, which pyproject.toml cannot express, so
``build_py`` copies it there: into ``build_lib`` for a wheel, and into the editable wheel's
root (the ``install`` command's ``install_lib``) for ``pip install -e``. See
``_mi_tspenv_startup.py`` for what it does.
"""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

PTH = "mi_tspenv_startup.pth"


class BuildPyWithPth(build_py):
    """``build_py`` that also puts :data:`PTH` at the root of the wheel."""

    def run(self) -> None:
        super().run()
        if self.editable_mode:
            root = self.get_finalized_command("install").install_lib
        else:
            root = self.build_lib
        self.copy_file(str(Path(__file__).parent / PTH), str(Path(root, PTH)), preserve_mode=0)


setup(cmdclass={"build_py": BuildPyWithPth})
