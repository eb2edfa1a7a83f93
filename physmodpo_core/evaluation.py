"""Evaluation metrics (REFERENCE "Metrics"), all on the tracked motions X'.

Pure functions on arrays, plus :func:`evaluate_tracked`, which computes one table row
from tracked results.

* :func:`r_precision` — R@1/2/3 and MM-Dist in batches of ``batch_size`` (text, motion)
  pairs with distinct captions, Euclidean distances in the judge's space.
* :func:`fid` — Frechet distance between Gaussians fitted to two embedding sets.
* :func:`diversity` — mean Euclidean distance over random pairs of embeddings.
* :func:`m2t_score` — mean over samples of (cos(motion_i, text_i) + 1) / 2.
* :func:`control_errors` — Err (mean distance to the hints over controlled entries),
  Traj err 0.2 / 0.5 (share of sequences with any controlled entry off by more than
  0.2 / 0.5 m) and Loc err 0.5 (share of controlled entries off by more than 0.5 m),
  each first per sequence, then averaged over the sequences that have control.
  The paper calls Err a "masked MSE"; its figures (metres, OmniControl's protocol) are
  the mean *distance*, as REFERENCE states, which is what this computes.

Failed tracks (:func:`evaluate_tracked`): every metric is computed on what was simulated
(X' up to the fall), and the failure is counted in ``success``. For the control errors
a track that ended early holds its last simulated pose for the remaining frames (the
character lies where it fell), so missed targets count as errors instead of vanishing.
"""

from __future__ import annotations

import warnings
from typing import Any, Sequence

import numpy as np

from .metrics import foot_skating_ratio, jerk

__all__ = ["r_precision", "fid", "diversity", "m2t_score", "control_errors", "padded_positions",
           "tracking_errors", "evaluate_tracked", "evaluation_row", "ROW_KEYS"]

#: the keys of :func:`evaluate_tracked`, in table order
ROW_KEYS = ("N", "success", "tracker_success", "FID", "R@1", "R@2", "R@3", "MM-Dist", "M2T", "Diversity", "Jerk",
            "Skating", "Err", "Traj err 0.2", "Traj err 0.5", "Loc err 0.5", "track_error")


def _emb(x: Any, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] == 0:
        raise ValueError(f"{name} must be a non-empty (N, D) array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return a


def _distinct_caption_batches(texts: Sequence[str], batch_size: int, seed: int) -> list[list[int]]:
    """Shuffle (seeded) and fill batches greedily so that no batch holds a caption twice."""
    order = np.random.default_rng(seed).permutation(len(texts))
    batches: list[list[int]] = []
    captions: list[set[str]] = []
    for i in order:
        t = texts[int(i)]
        for b, c in zip(batches, captions):
            if len(b) < batch_size and t not in c:
                b.append(int(i))
                c.add(t)
                break
        else:
            batches.append([int(i)])
            captions.append({t})
    return batches


def r_precision(motion_emb, text_emb, texts: Sequence[str], batch_size: int = 32, seed: int = 0) -> dict[str, float]:
    """R@1, R@2, R@3 and MM-Dist of paired embeddings (row i of both belongs to ``texts[i]``).

    The pairs are shuffled with ``seed`` into batches of ``batch_size`` holding distinct
    captions; within a batch each motion ranks the batch's texts by Euclidean distance,
    R@k is the share of motions whose own text is among the k nearest (ties count in the
    motion's favour: rank = number of strictly nearer texts). The last, smaller batch is
    kept when it holds at least 2 pairs (a single pair is dropped: it would be trivially
    right); R@k of a smaller batch is easier, so compare rows with the same N.
    MM-Dist is the mean distance between each motion and its own text over the pairs used.
    """
    m, t = _emb(motion_emb, "motion embeddings"), _emb(text_emb, "text embeddings")
    if m.shape != t.shape or len(texts) != m.shape[0]:
        raise ValueError(f"motion embeddings {m.shape}, text embeddings {t.shape} and {len(texts)} texts must match")
    if batch_size < 2:
        raise ValueError(f"batch_size must be >= 2, got {batch_size}")
    batches = [b for b in _distinct_caption_batches(list(map(str, texts)), batch_size, seed) if len(b) >= 2]
    if not batches:
        raise ValueError("r_precision needs at least 2 pairs with distinct captions")
    hits = np.zeros(3)
    dists = []
    n = 0
    for b in batches:
        d = np.linalg.norm(m[b][:, None, :] - t[b][None, :, :], axis=-1)  # (n, n): motion i to text j
        own = np.diag(d)
        rank = np.sum(d < own[:, None], axis=1)
        for k in range(3):
            hits[k] += np.sum(rank <= k)
        dists.append(own)
        n += len(b)
    r = hits / n
    return {"R@1": float(r[0]), "R@2": float(r[1]), "R@3": float(r[2]), "MM-Dist": float(np.concatenate(dists).mean())}


def fid(real_emb, gen_emb, eps: float = 1e-6) -> float:
    """Frechet distance between Gaussians fitted to two embedding sets (N, D), each N >= 2.

    ``||mu_r - mu_g||^2 + tr(S_r + S_g - 2 (S_r S_g)^{1/2})``; when the square root is
    singular (not finite), ``eps`` is added to both covariances' diagonals.
    """
    from scipy import linalg

    a, b = _emb(real_emb, "real embeddings"), _emb(gen_emb, "generated embeddings")
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"embedding widths differ: {a.shape[1]} vs {b.shape[1]}")
    if a.shape[0] < 2 or b.shape[0] < 2:
        raise ValueError(f"fid needs at least 2 embeddings per set, got {a.shape[0]} and {b.shape[0]}")
    mu1, mu2 = a.mean(0), b.mean(0)
    s1, s2 = np.atleast_2d(np.cov(a, rowvar=False)), np.atleast_2d(np.cov(b, rowvar=False))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", linalg.LinAlgWarning)
        covmean = linalg.sqrtm(s1 @ s2)
        singular = any(issubclass(w.category, linalg.LinAlgWarning) for w in caught)
    if singular or not np.all(np.isfinite(covmean)):
        off = np.eye(s1.shape[0]) * eps
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", linalg.LinAlgWarning)
            covmean = linalg.sqrtm((s1 + off) @ (s2 + off))
    covmean = np.real(covmean)
    diff = mu1 - mu2
    return float(max(diff @ diff + np.trace(s1) + np.trace(s2) - 2.0 * np.trace(covmean), 0.0))


def diversity(emb, pairs: int = 300, seed: int = 0) -> float:
    """Mean Euclidean distance over ``pairs`` random pairs of distinct rows (seeded); N >= 2."""
    e = _emb(emb, "embeddings")
    n = e.shape[0]
    if n < 2:
        raise ValueError("diversity needs at least 2 embeddings")
    if pairs < 1:
        raise ValueError(f"pairs must be >= 1, got {pairs}")
    rng = np.random.default_rng(seed)
    i = rng.integers(0, n, size=pairs)
    j = (i + rng.integers(1, n, size=pairs)) % n  # never i itself
    return float(np.linalg.norm(e[i] - e[j], axis=-1).mean())


def m2t_score(motion_emb, text_emb) -> float:
    """Mean over samples of (cos(motion_i, text_i) + 1) / 2, in [0, 1]."""
    m, t = _emb(motion_emb, "motion embeddings"), _emb(text_emb, "text embeddings")
    if m.shape != t.shape:
        raise ValueError(f"motion embeddings {m.shape} and text embeddings {t.shape} must match")
    cos = np.sum(m * t, axis=1) / np.maximum(np.linalg.norm(m, axis=1) * np.linalg.norm(t, axis=1), 1e-12)
    return float(np.mean((np.clip(cos, -1, 1) + 1.0) / 2.0))


def padded_positions(motion, n_frames: int) -> np.ndarray:
    """Joint positions (n_frames, J, 3) of ``motion``, the last frame held past its end (a track that ended early)."""
    p = np.asarray(motion.positions)
    if p.shape[0] >= n_frames:
        return p[:n_frames]
    return np.concatenate([p, np.repeat(p[-1:], n_frames - p.shape[0], axis=0)])


def control_errors(motions: Sequence, conditions: Sequence) -> dict[str, float]:
    """Err, Traj err 0.2, Traj err 0.5 and Loc err 0.5 of tracked motions against their conditions' hints.

    Only conditions with control count; every value is NaN when none has control. A
    motion shorter than its condition holds its last frame (see the module docstring).
    """
    motions, conditions = list(motions), list(conditions)
    if len(motions) != len(conditions):
        raise ValueError(f"{len(motions)} motions but {len(conditions)} conditions")
    err, traj2, traj5, loc5 = [], [], [], []
    for i, (m, c) in enumerate(zip(motions, conditions)):
        if not c.has_control:
            continue
        p = padded_positions(m, c.n_frames)
        if p.shape[:2] != c.mask.shape:
            raise ValueError(f"condition {c.id or i!r}: hints for {c.mask.shape} (frames, joints), "
                             f"motion {m.name!r} has {p.shape[1]} joints")
        d = np.linalg.norm(p - c.targets, axis=-1)[c.mask]
        err.append(d.mean())
        traj2.append(float(np.any(d > 0.2)))
        traj5.append(float(np.any(d > 0.5)))
        loc5.append(float(np.mean(d > 0.5)))
    if not err:
        return {"Err": float("nan"), "Traj err 0.2": float("nan"), "Traj err 0.5": float("nan"),
                "Loc err 0.5": float("nan")}
    return {"Err": float(np.mean(err)), "Traj err 0.2": float(np.mean(traj2)), "Traj err 0.5": float(np.mean(traj5)),
            "Loc err 0.5": float(np.mean(loc5))}


def tracking_errors(result) -> np.ndarray:
    """Per-frame mean body position error (m) of a track: the tracker's ``body_pos_error``
    diagnostic when it has one, else computed from the joint positions of X' and X."""
    e = result.diagnostics.get("body_pos_error") if result.diagnostics else None
    if e is not None and len(e):
        return np.asarray(e, dtype=np.float64)
    n = result.motion.n_frames
    return np.linalg.norm(result.motion.positions - result.reference.positions[:n], axis=-1).mean(-1)


def _feet(skeleton, names: Sequence[str]) -> list[int]:
    idx = [skeleton.index(n) for n in names if n in skeleton.joint_names]
    if not idx:
        idx = [i for i, n in enumerate(skeleton.joint_names) if "ankle" in n][:2]
    return idx


def evaluate_tracked(results: Sequence, conditions: Sequence, judge, real_emb, *, batch_size: int = 32,
                   diversity_pairs: int = 300, success_threshold: float = 0.5, seed: int = 0,
                   feet: Sequence[str] = ("left_foot", "right_foot")) -> dict[str, float]:
    """One table row (keys :data:`ROW_KEYS`) from tracked results and their conditions.

    ``judge`` is the evaluation text-motion model (duck-typed: ``encode_motions(list[Motion])``
    and ``encode_texts(list[str])`` giving (N, D) arrays); ``real_emb`` (M, D) are its
    embeddings of the real motions (FID reference). Metrics:
    FID, R@1/2/3, MM-Dist (:func:`r_precision`), M2T (:func:`m2t_score`), Diversity,
    Jerk (m/s^3) and Skating (foot skating ratio) averaged over tracks, the control errors
    (metres; NaN without control), ``success`` (share of tracks that ran to the end with a
    maximum per-frame mean body error <= ``success_threshold``, PHC-style),
    ``tracker_success`` (share the tracker itself reported successful) and ``track_error``
    (mean over tracks of the per-frame mean body position error, in *centimetres*), and N.
    Failed tracks count with what was simulated; a metric that needs more samples than
    there are (FID, Diversity with fewer than 2, R-precision) is NaN.
    """
    results, conditions = list(results), list(conditions)
    if not results:
        raise ValueError("evaluate_tracked: no tracked results")
    if len(results) != len(conditions):
        raise ValueError(f"evaluate_tracked: {len(results)} results but {len(conditions)} conditions")
    motions = [r.motion for r in results]
    texts = [c.text for c in conditions]
    m = np.asarray(judge.encode_motions(motions), dtype=np.float64)
    t = np.asarray(judge.encode_texts(texts), dtype=np.float64)
    nan = float("nan")
    row: dict[str, float] = {"N": float(len(results))}
    row["FID"] = fid(real_emb, m) if len(results) >= 2 and np.asarray(real_emb).shape[0] >= 2 else nan
    if len(set(texts)) >= 2:
        row.update(r_precision(m, t, texts, batch_size=batch_size, seed=seed))
    else:
        row.update({"R@1": nan, "R@2": nan, "R@3": nan,
                    "MM-Dist": float(np.linalg.norm(m - t, axis=-1).mean())})
    row["M2T"] = m2t_score(m, t)
    row["Diversity"] = diversity(m, diversity_pairs, seed) if len(results) >= 2 else nan
    row["Jerk"] = float(np.mean([jerk(mo.positions, mo.fps) for mo in motions]))
    row["Skating"] = float(np.mean([foot_skating_ratio(mo.positions, mo.fps, _feet(mo.skeleton, feet))
                                  for mo in motions]))
    row.update(control_errors(motions, conditions))
    errs = [tracking_errors(r) for r in results]
    row["success"] = float(np.mean([bool(r.success) and float(np.max(e)) <= success_threshold
                                    for r, e in zip(results, errs)]))
    row["tracker_success"] = float(np.mean([bool(r.success) for r in results]))
    row["track_error"] = 100.0 * float(np.mean([e.mean() for e in errs]))
    return {k: row[k] for k in ROW_KEYS}


#: the same function under its other name
evaluation_row = evaluate_tracked
