"""The preset scenarios: one TOML file each, beside this module (``pse cases``).

Reading the list needs nothing but the standard library, so ``pse cases`` answers at once.
"""
from __future__ import annotations

import sys
from importlib import resources

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _files():
    return sorted((f for f in resources.files(__name__).iterdir() if f.name.endswith(".toml")),
                  key=lambda f: f.name)


def list_cases() -> dict[str, str]:
    """Preset name -> its one-line description."""
    return {f.name[:-5]: tomllib.loads(f.read_text()).get("description", "") for f in _files()}


def preset_text(name: str) -> str | None:
    """The TOML text of preset ``name``, or None if there is none."""
    f = resources.files(__name__) / f"{name}.toml"
    return f.read_text() if f.is_file() else None
