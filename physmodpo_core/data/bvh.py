"""A BVH (Biovision hierarchy) reader with numpy forward kinematics.

Any hierarchy and any channel order are accepted: each joint may carry position
and/or rotation channels in any order, and ``End Site`` blocks become leaf
joints named ``<parent>_End``. Rotation channels are degrees, applied
intrinsically in the order they are listed (``Zrotation Xrotation Yrotation``
gives ``Rz @ Rx @ Ry``).

Translation convention: a joint *with* position channels takes its local
translation from them (they replace the OFFSET, as in the Bandai-Namco and CMU
files, whose per-joint position channels repeat the offset); a joint without
position channels uses its OFFSET.

Positions come out in the file's own units and axes; the caller (a joint map)
decides the unit and up axis.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..rotations import euler_to_matrix
from ..types import MotionError

__all__ = ["BVH", "parse_bvh", "read_bvh"]

_POS = {"xposition": 0, "yposition": 1, "zposition": 2}
_ROT = {"xrotation": "x", "yrotation": "y", "zrotation": "z"}


@dataclass(frozen=True, eq=False)
class BVH:
    """A parsed BVH file.

    Attributes:
        name: the file name (used in error messages and as the clip name).
        joint_names: joints in file order, End Sites included (``<parent>_End``).
        parents: parent index per joint (-1 for the root).
        offsets: (J, 3) OFFSET per joint, file units.
        channels: per joint, the tuple of channel names in file order (empty for End Sites).
        is_end_site: per joint, True for End Sites.
        frame_time: seconds per frame.
        values: (F, C) the MOTION values.
    """

    name: str
    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    is_end_site: tuple[bool, ...]
    frame_time: float
    values: np.ndarray

    @property
    def n_frames(self) -> int:
        return self.values.shape[0]

    @property
    def fps(self) -> float:
        fps = 1.0 / self.frame_time
        # "0.0333333" means 30 fps: snap rates within 0.01% of an integer
        return float(round(fps)) if abs(fps - round(fps)) < 1e-4 * fps else fps

    def index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise MotionError(f"{self.name}: no joint {name!r} in the hierarchy") from None

    def fk(self) -> tuple[np.ndarray, np.ndarray]:
        """Global joint positions (F, J, 3) in file units and orientations (F, J, 3, 3)."""
        n_f, n_j = self.n_frames, len(self.joint_names)
        pos = np.zeros((n_f, n_j, 3))
        glob = np.zeros((n_f, n_j, 3, 3))
        col = 0
        for j in range(n_j):
            chans = self.channels[j]
            vals = self.values[:, col:col + len(chans)]
            col += len(chans)
            trans = np.broadcast_to(self.offsets[j], (n_f, 3)).copy()
            pos_idx = [(k, _POS[c]) for k, c in enumerate(chans) if c in _POS]
            if pos_idx:
                trans = np.zeros((n_f, 3))
                for k, axis in pos_idx:
                    trans[:, axis] = vals[:, k]
            rot_idx = [(k, _ROT[c]) for k, c in enumerate(chans) if c in _ROT]
            if rot_idx:
                order = "".join(a for _, a in rot_idx)
                local = euler_to_matrix(np.deg2rad(vals[:, [k for k, _ in rot_idx]]), order)
            else:
                local = np.broadcast_to(np.eye(3), (n_f, 3, 3))
            p = self.parents[j]
            if p < 0:
                pos[:, j] = trans
                glob[:, j] = local
            else:
                pos[:, j] = pos[:, p] + np.einsum("fij,fj->fi", glob[:, p], trans)
                glob[:, j] = glob[:, p] @ local
        return pos, glob


def parse_bvh(text: str, name: str = "<bvh>") -> BVH:
    """Parse BVH text; every defect raises :class:`MotionError` naming ``name``."""

    def err(msg: str) -> MotionError:
        return MotionError(f"{name}: {msg}")

    lines = text.splitlines()
    # ---- hierarchy
    tokens: list[tuple[int, str]] = []
    motion_line = None
    for ln, line in enumerate(lines):
        stripped = line.strip()
        if stripped.upper() == "MOTION":
            motion_line = ln
            break
        for tok in stripped.split():
            tokens.append((ln + 1, tok))
    if not tokens or tokens[0][1].upper() != "HIERARCHY":
        raise err("does not start with HIERARCHY")
    if motion_line is None:
        raise err("no MOTION section")

    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    end_site: list[bool] = []
    stack: list[int] = []  # joint index per open brace
    pending: int | None = None  # joint declared, waiting for its '{'
    has_offset: set[int] = set()
    has_channels: set[int] = set()
    i = 1
    n_roots = 0

    def take(k: int, what: str) -> list[str]:
        nonlocal i
        if i + k > len(tokens):
            raise err(f"hierarchy ends inside {what}")
        out = [t for _, t in tokens[i:i + k]]
        i += k
        return out

    while i < len(tokens):
        ln, tok = tokens[i]
        up = tok.upper()
        i += 1
        if up in ("ROOT", "JOINT"):
            if pending is not None:
                raise err(f"line {ln}: joint {names[pending]!r} has no opening brace")
            if up == "ROOT":
                if stack or n_roots:
                    raise err(f"line {ln}: ROOT must be the single top-level joint")
                n_roots += 1
            elif not stack:
                raise err(f"line {ln}: JOINT outside of any joint block")
            (jname,) = take(1, "a joint name")
            if stack and end_site[stack[-1]]:
                raise err(f"line {ln}: End Site cannot have children")
            names.append(jname)
            parents.append(stack[-1] if stack else -1)
            offsets.append([0.0, 0.0, 0.0])
            channels.append(())
            end_site.append(False)
            pending = len(names) - 1
        elif up == "END":
            (site,) = take(1, "End Site")
            if site.upper() != "SITE":
                raise err(f"line {ln}: expected 'End Site', got 'End {site}'")
            if not stack:
                raise err(f"line {ln}: End Site outside of any joint block")
            parent = stack[-1]
            names.append(f"{names[parent]}_End")
            parents.append(parent)
            offsets.append([0.0, 0.0, 0.0])
            channels.append(())
            end_site.append(True)
            pending = len(names) - 1
        elif tok == "{":
            if pending is None:
                raise err(f"line {ln}: unexpected '{{'")
            stack.append(pending)
            pending = None
        elif tok == "}":
            if not stack:
                raise err(f"line {ln}: unbalanced '}}'")
            j = stack.pop()
            if j not in has_offset:
                raise err(f"joint {names[j]!r} has no OFFSET")
            if not end_site[j] and j not in has_channels:
                raise err(f"joint {names[j]!r} has no CHANNELS")
        elif up == "OFFSET":
            if not stack or pending is not None:
                raise err(f"line {ln}: OFFSET outside of a joint block")
            vals = take(3, "OFFSET")
            try:
                offsets[stack[-1]] = [float(v) for v in vals]
            except ValueError:
                raise err(f"line {ln}: OFFSET needs 3 numbers, got {' '.join(vals)!r}") from None
            has_offset.add(stack[-1])
        elif up == "CHANNELS":
            if not stack or pending is not None:
                raise err(f"line {ln}: CHANNELS outside of a joint block")
            j = stack[-1]
            if end_site[j]:
                raise err(f"line {ln}: End Site cannot have CHANNELS")
            (count,) = take(1, "CHANNELS")
            try:
                n = int(count)
            except ValueError:
                raise err(f"line {ln}: CHANNELS count {count!r} is not an integer") from None
            chans = tuple(c.lower() for c in take(n, "CHANNELS"))
            for c in chans:
                if c not in _POS and c not in _ROT:
                    raise err(f"line {ln}: unknown channel {c!r}")
            channels[j] = chans
            has_channels.add(j)
        else:
            raise err(f"line {ln}: unknown keyword {tok!r}")
    if pending is not None:
        raise err(f"joint {names[pending]!r} has no opening brace")
    if stack:
        raise err(f"unbalanced braces: joint {names[stack[-1]]!r} is never closed")
    if not names:
        raise err("hierarchy has no joints")

    # ---- motion
    n_channels = sum(len(c) for c in channels)
    header: dict[str, str] = {}
    ln = motion_line + 1
    while ln < len(lines) and len(header) < 2:
        line = lines[ln].strip()
        ln += 1
        if not line:
            continue
        key, sep, value = line.partition(":")
        key = " ".join(key.split()).lower()
        if not sep or key not in ("frames", "frame time"):
            raise err(f"line {ln}: expected 'Frames:' and 'Frame Time:', got {line[:40]!r}")
        header[key] = value.strip()
    try:
        n_frames = int(header["frames"])
        frame_time = float(header["frame time"])
    except (KeyError, ValueError):
        raise err("MOTION section needs an integer 'Frames:' and a number 'Frame Time:'") from None
    if n_frames <= 0:
        raise err(f"zero frames (Frames: {n_frames})")
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise err(f"Frame Time must be positive, got {frame_time}")
    rows = [line.split() for line in lines[ln:] if line.strip()]
    if len(rows) != n_frames:
        raise err(f"header says {n_frames} frames, the file holds {len(rows)}")
    for k, r in enumerate(rows):
        if len(r) != n_channels:
            raise err(f"frame {k} has {len(r)} values, the hierarchy declares {n_channels} channels")
    try:
        values = np.array(rows, dtype=np.float64).reshape(n_frames, n_channels)
    except ValueError:
        raise err("MOTION holds a value that is not a number") from None
    if not np.all(np.isfinite(values)):
        bad = int(np.argwhere(~np.isfinite(values))[0, 0])
        raise err(f"frame {bad} holds NaN or infinite values")
    return BVH(name=name, joint_names=tuple(names), parents=tuple(parents),
               offsets=np.array(offsets, dtype=np.float64), channels=tuple(channels),
               is_end_site=tuple(end_site), frame_time=frame_time, values=values)


def read_bvh(path: str | Path) -> BVH:
    """Read and parse a BVH file (errors name the file)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise MotionError(f"{path}: no such file") from None
    except OSError as e:
        raise MotionError(f"{path}: cannot read ({e.strerror})") from None
    return parse_bvh(text, name=str(path))
