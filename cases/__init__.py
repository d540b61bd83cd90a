"""The paper's scenes as TOML data files, loadable by name (DESIGN.md "Cases").

``names()`` lists them; ``path(name)`` is the file, ``read_text(name)`` its text. The files
are package data, found through importlib.resources, so they work from an installed
package too. Load one as a scene with ``deto_newton.load_case(name, **overrides)``.
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path

_SUFFIX = ".toml"


def _folder():
    return resources.files(__name__)


def names() -> list[str]:
    """Sorted names of the built-in cases."""
    return sorted(entry.name[: -len(_SUFFIX)] for entry in _folder().iterdir() if entry.name.endswith(_SUFFIX))


def _entry(name: str):
    if name not in names():
        raise ValueError(f"case {name!r} is unknown; available: {', '.join(names())}")
    return _folder() / f"{name}{_SUFFIX}"


def path(name: str) -> Path:
    """The TOML file of case ``name``."""
    return Path(str(_entry(name)))


def read_text(name: str) -> str:
    """The TOML text of case ``name``."""
    return _entry(name).read_text(encoding="utf-8")
