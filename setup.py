"""Build hook: ship the repository's ``configs/`` and ``splits/`` inside the package (project metadata is in
pyproject.toml).

The folders stay at the repository root (where the README and the tests name them); the wheel gets copies
under ``plgin_train/_resources/``, which ``plgin_train.resources`` uses when no checkout is around.
"""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
#: Folder -> the files of it that ship (not e.g. ground-truth .npz files exported next to the split files).
RESOURCES = {"configs": "*.yaml", "splits": "*.txt"}


class BuildPyWithResources(build_py):
    """``build_py`` that also copies ``configs/`` and ``splits/`` into ``plgin_train/_resources/``."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return  # an editable install reads the repository's folders directly
        for name, pattern in RESOURCES.items():
            target = Path(self.build_lib) / "plgin_train" / "_resources" / name
            for source in sorted((ROOT / name).rglob(pattern)):
                destination = target / source.relative_to(ROOT / name)
                self.mkpath(str(destination.parent))
                self.copy_file(str(source), str(destination))


setup(cmdclass={"build_py": BuildPyWithResources})
