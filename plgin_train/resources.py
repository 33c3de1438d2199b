"""Where the project's configs and splits are: the repository's folders, or the copies inside the package.

A source checkout reads ``configs/`` and ``splits/`` at the repository root (editing them takes effect at
once). The wheel ships copies of both under ``plgin_train/_resources/`` (``setup.py``'s build step copies
them there), which are used when the package is not inside a checkout, e.g. after ``pip install .``.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
#: The checkout root when the package is imported from one (it holds ``pyproject.toml``).
_REPOSITORY = PACKAGE_DIR.parent
#: Folder of the copies shipped in the wheel.
PACKAGED_DIR = PACKAGE_DIR / "_resources"
#: The folders the wheel ships.
RESOURCE_NAMES = ("configs", "splits")


def resource_dir(name: str) -> Path:
    """``configs`` or ``splits``: the repository's folder in a source checkout, else the packaged copy."""
    repository = _REPOSITORY / name
    if (_REPOSITORY / "pyproject.toml").is_file() and repository.is_dir():
        return repository
    return PACKAGED_DIR / name


CONFIGS_DIR = resource_dir("configs")
SPLITS_DIR = resource_dir("splits")


def available_configs(configs_dir: Path = CONFIGS_DIR) -> list[str]:
    """Bare config names (``monodepth2_wcl``, ``ablation/wcl_lambda0.5``), sorted."""
    return sorted(p.relative_to(configs_dir).with_suffix("").as_posix() for p in configs_dir.rglob("*.yaml"))


def find_config(name: str | Path, configs_dir: Path = CONFIGS_DIR) -> Path | None:
    """The config file ``name`` refers to, or None.

    Tried in order: the path itself (relative to the working directory); a name under ``configs_dir`` with or
    without ``.yaml`` (``monodepth2_wcl``, ``ablation/wcl_lambda0.5.yaml``); and a repository-style path
    ``configs/<name>.yaml``, so the README's commands also work outside the checkout.
    """
    path = Path(name).expanduser()
    if path.is_file():
        return path
    if path.is_absolute():
        return None
    relative = Path(*path.parts[1:]) if path.parts[:1] == ("configs",) and len(path.parts) > 1 else path
    for candidate in (configs_dir / relative, configs_dir / f"{relative}.yaml"):
        if candidate.is_file():
            return candidate
    return None
