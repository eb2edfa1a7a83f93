"""physmodpo_data: the embedded motion data (a retargeted Bandai-Namco subset, CC BY-NC 4.0).

See ``LICENSE-DATA.md`` for the attribution and ``README.md`` for how it was built.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["default_path", "DEFAULT_NAME"]

DEFAULT_NAME = "bandai_namco_default.npz"


def default_path() -> Path:
    """Path of the embedded default dataset file."""
    return Path(__file__).resolve().parent / DEFAULT_NAME
