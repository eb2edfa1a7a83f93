"""Reproducible, stratified train/val/test splits by clip.

Each clip gets a pseudo-random key ``sha256(seed:name)``; within each content
label the clips are ordered by that key and the first ``round(test * n)`` go to
test, the next ``round(val * n)`` to val, the rest to train. A label with at
least 3 clips always has one clip in test and one in train (and, with >= 3,
val takes one only when the rounding gives it). Adding or removing clips of one
label never moves clips of another.
"""

from __future__ import annotations

import hashlib
from collections import defaultdict
from typing import Sequence

__all__ = ["assign_splits", "clip_key", "SPLITS"]

SPLITS = ("train", "val", "test")


def clip_key(name: str, seed: int = 0) -> int:
    return int.from_bytes(hashlib.sha256(f"{seed}:{name}".encode()).digest()[:8], "big")


def assign_splits(names: Sequence[str], contents: Sequence[str] | None = None, seed: int = 0,
                  val: float = 0.1, test: float = 0.1) -> dict[str, str]:
    """Clip name -> ``"train"``/``"val"``/``"test"``, stratified by content label."""
    if not (0 <= val < 1 and 0 <= test < 1 and val + test < 1):
        raise ValueError(f"split fractions must be in [0, 1) with val + test < 1, got val={val}, test={test}")
    if contents is None:
        contents = [""] * len(names)
    if len(contents) != len(names):
        raise ValueError("names and contents differ in length")
    if len(set(names)) != len(names):
        raise ValueError("clip names must be unique")
    groups: dict[str, list[str]] = defaultdict(list)
    for n, c in zip(names, contents):
        groups[str(c)].append(n)
    out: dict[str, str] = {}
    for _, members in sorted(groups.items()):
        members = sorted(members, key=lambda n: (clip_key(n, seed), n))
        k = len(members)
        n_test = int(round(test * k))
        n_val = int(round(val * k))
        if k >= 3:
            n_test = max(n_test, 1)
            n_val = min(n_val, k - n_test - 1)
        elif k == 2:
            n_test, n_val = (1 if test > 0 else 0), 0
        else:
            n_test, n_val = 0, 0
        for i, n in enumerate(members):
            out[n] = "test" if i < n_test else ("val" if i < n_test + n_val else "train")
    return out
