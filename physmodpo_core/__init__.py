"""physmodpo core: plugin interfaces, value types, registry, specs and the motion data model.

Importing this package discovers nothing and loads no simulator; plugins are
found on the first call to :func:`get_registry`.
"""

import os as _os
import sys as _sys
from importlib.metadata import PackageNotFoundError, version as _version

# MuJoCo picks its OpenGL backend when it is first imported: on a headless Linux machine make
# that EGL (offscreen rendering) unless the user chose otherwise.
if _sys.platform.startswith("linux") and not _os.environ.get("DISPLAY"):
    _os.environ.setdefault("MUJOCO_GL", "egl")

from .hookspecs import hookimpl
from .interfaces import KINDS, Embodiment, Generator, PairSelector, Reward, Tracker
from .params import SpecError
from .registry import PluginInfo, Registry, RegistryError, get_registry
from .skeleton import Skeleton, fk, fk_torch, smpl_skeleton
from .types import CANONICAL_FPS, Condition, Motion, MotionError, PreferencePair, RewardScores, TrackResult

try:
    __version__ = _version("physmodpo")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.0.0+src"

__all__ = [
    "__version__", "hookimpl", "KINDS", "Embodiment", "Generator", "PairSelector", "Reward", "Tracker",
    "SpecError", "PluginInfo", "Registry", "RegistryError", "get_registry", "Skeleton", "fk", "fk_torch",
    "smpl_skeleton", "CANONICAL_FPS", "Condition", "Motion", "MotionError", "PreferencePair",
    "RewardScores", "TrackResult",
]
