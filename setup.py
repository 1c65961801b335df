"""Ships ``eqa-gymnasium.pth`` at the root of the wheel (see src/eqa/_gymnasium.py).

Everything else is in pyproject.toml. Editable installs do not carry a build's extra files, so
the Makefile copies the same file into the virtual environment's site-packages.
"""

import os

from setuptools import setup
from setuptools.command.build_py import build_py

PTH = "eqa-gymnasium.pth"


class BuildPyWithPth(build_py):
    """build_py, plus the start-up hook that registers the env with Gymnasium."""

    def run(self):
        """Build the packages, then put the hook beside them."""
        super().run()
        self.copy_file(os.path.join("src", PTH), os.path.join(self.build_lib, PTH))

    def get_outputs(self, include_bytecode=1):
        """The packages' files and the hook (what the wheel records)."""
        return [*super().get_outputs(include_bytecode), os.path.join(self.build_lib, PTH)]


setup(cmdclass={"build_py": BuildPyWithPth})
