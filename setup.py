"""Build step: the wheel carries the configuration templates, the systemd files and the docs as package data.

They stay where they are in the repository (``config/``, ``systemd/``, ``docs/``); ``build_py`` copies them
into ``presscontrol/_data/`` of the build, so an installed wheel finds them with
:func:`presscontrol.data.data_path` (a checkout finds them at the top of the clone). Everything else is in
pyproject.toml.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py as _build_py

DATA_DIRS = ("config", "systemd", "docs")


class build_py(_build_py):
    def run(self):
        super().run()
        if self.editable_mode:  # an editable install reads them from the checkout
            return
        top = Path(__file__).resolve().parent
        dest = Path(self.build_lib) / "presscontrol" / "_data"
        for d in DATA_DIRS:
            src = top / d
            if not src.is_dir():
                raise SystemExit(f"setup.py: {src} is missing (the wheel must carry {', '.join(DATA_DIRS)})")
            shutil.rmtree(dest / d, ignore_errors=True)
            shutil.copytree(src, dest / d, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", ".*"))


setup(cmdclass={"build_py": build_py})
