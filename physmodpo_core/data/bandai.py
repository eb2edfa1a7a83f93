"""The Bandai-Namco-Research-Motiondataset: labels, clip selection and the default-set build.

:func:`build_default` imports every clip of dataset-1 and a stratified subset
of dataset-2 (``per_combo`` clips per content x style, chosen by a seeded hash
of the clip name), retargets them to SMPL with the project's own BVH importer
(:mod:`.bvh`, :mod:`.joint_maps` ``bandai``, :mod:`.retarget`), adds captions
and splits, and writes one compact ``.npz`` (:func:`.dataset.save_motions`).
"""

from __future__ import annotations

import json
import tarfile
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..types import MotionError
from .captions import make_captions
from .splits import assign_splits, clip_key

__all__ = ["BandaiClip", "find_dataset_dirs", "list_clips", "select_default", "build_default", "LICENSE_LINE"]

LICENSE_LINE = ("Bandai-Namco-Research-Motiondataset, Bandai Namco Research Inc., CC BY-NC 4.0, non-commercial use; "
                "processed subset: retargeted to the SMPL skeleton by physmodpo")


@dataclass(frozen=True)
class BandaiClip:
    name: str  # file stem, e.g. dataset-1_walk_normal_001
    path: Path
    dataset: str  # "dataset-1" / "dataset-2"
    content: str  # label without the dataset prefix
    style: str


def find_dataset_dirs(source: str | Path) -> dict[str, Path]:
    """``{"dataset-1": dir, "dataset-2": dir}`` under ``source``; extracts ``dataset-*.tar.xz`` to /tmp if needed."""
    source = Path(source)
    if not source.exists():
        raise MotionError(f"{source}: no such directory")
    out: dict[str, Path] = {}
    for k in (1, 2):
        for cand in (source / f"bandai-namco-{k}", source / f"dataset-{k}", source):
            if (cand / "cfg" / "content_label.txt").exists() and any((cand / "data").glob(f"dataset-{k}_*.json")):
                out[f"dataset-{k}"] = cand
                break
        else:
            archive = source / f"dataset-{k}.tar.xz"
            if archive.exists():
                dest = Path(tempfile.gettempdir()) / "physmodpo_bandai"
                target = dest / f"bandai-namco-{k}"
                if not (target / "cfg" / "content_label.txt").exists():
                    dest.mkdir(parents=True, exist_ok=True)
                    with tarfile.open(archive, "r:xz") as tf:
                        tf.extractall(dest, filter="data")
                if not (target / "cfg").exists():
                    raise MotionError(f"{archive}: does not hold bandai-namco-{k}/")
                out[f"dataset-{k}"] = target
    if not out:
        raise MotionError(f"{source}: holds neither bandai-namco-1/2 folders nor dataset-1/2.tar.xz")
    return out


def _labels(folder: Path, kind: str) -> list[str]:
    path = folder / "cfg" / f"{kind}_label.txt"
    try:
        return [ln.strip() for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip()]
    except FileNotFoundError:
        raise MotionError(f"{path}: missing label file") from None


def list_clips(folder: Path, dataset: str) -> list[BandaiClip]:
    contents, styles = _labels(folder, "content"), _labels(folder, "style")
    clips = []
    for js in sorted((folder / "data").glob(f"{dataset}_*.json")):
        bvh = js.with_suffix(".bvh")
        if not bvh.exists():
            continue
        try:
            lab = json.loads(js.read_text(encoding="utf-8"))
            c, s = contents[int(lab["content"])], styles[int(lab["style"])]
        except (ValueError, KeyError, IndexError, TypeError):
            raise MotionError(f"{js}: bad label (expected {{\"content\": i, \"style\": j}} within cfg/*.txt)") from None
        strip = lambda x: x[len(dataset) + 1:] if x.startswith(dataset + "_") else x  # noqa: E731
        clips.append(BandaiClip(js.stem, bvh, dataset, strip(c), strip(s)))
    return clips


def select_default(dirs: dict[str, Path], per_combo: int = 3, seed: int = 0) -> list[BandaiClip]:
    """All of dataset-1 plus ``per_combo`` clips per (content, style) of dataset-2."""
    chosen: list[BandaiClip] = []
    if "dataset-1" in dirs:
        chosen.extend(list_clips(dirs["dataset-1"], "dataset-1"))
    if "dataset-2" in dirs:
        groups = defaultdict(list)
        for c in list_clips(dirs["dataset-2"], "dataset-2"):
            groups[(c.content, c.style)].append(c)
        for key in sorted(groups):
            members = sorted(groups[key], key=lambda c: (clip_key(c.name, seed), c.name))
            chosen.extend(members[:per_combo])
    return chosen


def build_default(source: str | Path, out: str | Path, per_combo: int = 3, seed: int = 0, iters: int = 150,
                  batch_frames: int = 3000, n_captions: int = 3, limit: int | None = None,
                  progress: Callable | None = None) -> dict:
    """Build the default dataset; returns the info dict (also stored in the file)."""
    import torch

    from .dataset import save_motions
    from .joint_maps import BANDAI, bvh_targets
    from .retarget import ANKLE_SOLE_HEIGHT, retarget_many

    torch.set_num_threads(1)
    t0 = time.time()
    dirs = find_dataset_dirs(source)
    clips = select_default(dirs, per_combo=per_combo, seed=seed)
    if limit is not None:
        clips = clips[:limit]
    if not clips:
        raise MotionError(f"{source}: no clips found")
    splits = assign_splits([c.name for c in clips], [c.content for c in clips], seed=seed)
    motions, reports = [], []
    batch: list[dict] = []
    bar = progress(total=len(clips), desc="retarget", unit="clip") if progress else None

    def flush():
        for m, r in retarget_many(batch, iters=iters):
            motions.append(m)
            reports.append(r)
        if bar is not None:
            bar.update(len(batch))
            bar.set_postfix(err_cm=f"{100 * sum(r.mean_error for r in reports) / len(reports):.2f}")
        batch.clear()

    frames = 0
    for c in clips:
        clip = bvh_targets(c.path, BANDAI)
        clip["name"] = c.name
        clip["meta"].update({
            "content": c.content, "style": c.style, "dataset": f"bandai-namco-{c.dataset[-1]}",
            "captions": make_captions(c.content, c.style, n=n_captions, seed=seed, key=c.name),
            "split": splits[c.name], "source": f"{c.dataset}/data/{c.path.name}",
            "license": "CC BY-NC 4.0 (Bandai Namco Research Inc.)",
        })
        batch.append(clip)
        frames += clip["targets"].shape[0]
        if frames >= batch_frames:
            flush()
            frames = 0
    if batch:
        flush()
    if bar is not None:
        bar.close()
    errs = [r.mean_error for r in reports]
    info = {
        "name": "bandai_namco_default",
        "license": LICENSE_LINE,
        "per_combo_dataset2": per_combo, "seed": seed, "fit_iters": iters,
        "fit_error_mean_m": float(sum(errs) / len(errs)),
        "fit_error_max_m": float(max(r.max_error for r in reports)),
        "ankle_sole_height_m": ANKLE_SOLE_HEIGHT, "foot_model": "physmodpo_core.feet",
        "build_seconds": round(time.time() - t0, 1),
    }
    info = save_motions(out, motions, info)
    return info
