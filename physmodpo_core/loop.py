"""The PhysMoDPO loop (paper, section 3): rounds of sample, track, score, select, train.

For every training prompt C (a caption and, for the spatial task, sparse joint
targets) a round

1. samples K kinematic candidates X_k = G(eps_k, C);
2. tracks each in simulation, X'_k = T(X_k) (the tracker is fixed);
3. scores the tracked X'_k with every reward;
4. builds at most one preference pair (X_win, X_lose) per prompt with the
   selector; rewards are measured on X' but the pair holds the kinematic X;
5. fine-tunes G with L = L_DPO + lambda_SFT * L_SFT.

The SFT baseline (DPO weight 0) is trained alongside on the *same* pairs, one
model copy of its own, so that the comparison isolates the preference term.

Everything is written to a run directory through :class:`~physmodpo_core.store.RunStore`;
a stage whose output exists is not run again, so a stopped run resumes where it
stopped. Layout::

    spec.json  prompts.json  summary.json
    round-1/samples.npz  tracks/  scores.json  pairs.json  history.json  generator.safetensors
    round-1/sft-history.json  round-1/sft-generator.safetensors
    eval/...   (see physmodpo_core.evaluate_run)
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .spec import ResolvedSpec
from .store import RunStore
from .types import Condition, Motion, PreferencePair, RewardScores, TrackResult

__all__ = ["Run", "prompts_for", "track_motions", "score_results", "select_pairs", "run_loop"]


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------------------ prompts
def _split_motions(dataset: str, split: str) -> list[Motion]:
    from .data.dataset import load_default, load_motions

    motions = load_default(split) if dataset == "default" else load_motions(dataset, split)
    if not motions:
        raise ValueError(f"data set {dataset!r} has no clips in split {split!r}")
    return motions


def prompts_for(spec: ResolvedSpec, split: str, n_prompts: int, seed: int) -> tuple[list[Condition], list[Motion]]:
    """The conditions of ``split`` (text, and control targets when the spec asks for them) and their clips.

    Clips are taken in data-set order after a seeded shuffle, ``n_prompts`` of them (0 = all);
    the real motions come back cropped to each condition's length.
    """
    from .control import make_conditions

    d = spec.spec.data
    motions = _split_motions(d.dataset, split)
    order = np.random.default_rng(seed).permutation(len(motions))
    if n_prompts:
        order = order[:n_prompts]
    chosen = [motions[i] for i in order]
    conds = make_conditions(chosen, density=d.control_density, joints=tuple(d.control_joints),
                            max_frames=d.max_frames, seed=seed)
    real = [m.slice(0, c.n_frames) for m, c in zip(chosen, conds)]
    return conds, real


# ------------------------------------------------------------------------------------------ stages
def track_motions(spec: ResolvedSpec, motions: Sequence[Motion], conditions: Sequence[Condition | None],
                  out_dir: Path, *, workers: int = 1, tracker_key: str = "tracker", tracker_name: str | None = None,
                  desc: str = "tracking", progress: bool = True) -> list[TrackResult]:
    """Track ``motions`` (results written under ``out_dir`` as they finish; finished ones are reused)."""
    from .executor import TrackTask, make_executor, track_many
    from .params import params_to_dict

    info, params = spec.plugins[tracker_key]
    emb_info, emb_params = spec.plugins["embodiment"]
    name = tracker_name or info.name
    tparams = params_to_dict(params) if name == info.name else {}
    tasks = [TrackTask.from_motion(m, tracker=name, tracker_params=tparams, embodiment=emb_info.name,
                                   embodiment_params=params_to_dict(emb_params), condition=c, seed=0)
             for m, c in zip(motions, conditions)]
    ex = make_executor("process" if workers > 1 else "serial", workers=workers)
    try:
        return track_many(tasks, ex, out_dir=out_dir, progress=progress, desc=desc)
    finally:
        ex.close()


def score_results(rewards: Sequence[Any], results: Sequence[TrackResult],
                  conditions: Sequence[Condition]) -> dict[str, np.ndarray]:
    """Reward name -> (N,) scores of the tracked results."""
    out = {}
    for r in rewards:
        s = np.asarray(r.score(list(results), list(conditions)), dtype=np.float64)
        if s.shape != (len(results),) or not np.all(np.isfinite(s)):
            raise ValueError(f"reward {r.name!r} returned {s.shape} scores (finite: {bool(np.all(np.isfinite(s)))}), "
                             f"expected {len(results)} finite values")
        out[r.name] = s
    return out


def select_pairs(selector, conditions: Sequence[Condition], candidates: Sequence[Sequence[Motion]],
                 scores: dict[str, np.ndarray], success: np.ndarray) -> list[dict]:
    """One record per condition that yields a pair: indices, scores and gap (JSON-ready)."""
    names = list(scores)
    k = len(candidates[0]) if candidates else 0
    records = []
    for i, (cond, cands) in enumerate(zip(conditions, candidates)):
        rs = [RewardScores({n: float(scores[n][i * k + j]) for n in names}) for j in range(k)]
        ok = [bool(success[i * k + j]) for j in range(k)]
        pair = selector.select(cond, list(cands), rs, ok)
        if pair is None:
            continue
        w = next(j for j, m in enumerate(cands) if m is pair.winner)
        lo = next(j for j, m in enumerate(cands) if m is pair.loser)
        records.append({"condition": i, "id": cond.id, "winner": w, "loser": lo, "gap": float(pair.gap),
                        "winner_scores": dict(pair.winner_scores.values), "loser_scores": dict(pair.loser_scores.values)})
    return records


def pairs_from_records(records: Sequence[dict], conditions: Sequence[Condition],
                       candidates: Sequence[Sequence[Motion]]) -> list[PreferencePair]:
    out = []
    for r in records:
        c = r["condition"]
        out.append(PreferencePair(conditions[c], candidates[c][r["winner"]], candidates[c][r["loser"]],
                                  RewardScores(r["winner_scores"]), RewardScores(r["loser_scores"]), r["gap"],
                                  {"winner": r["winner"], "loser": r["loser"]}))
    return out


def _group(flat: Sequence[Motion], k: int) -> list[list[Motion]]:
    return [list(flat[i:i + k]) for i in range(0, len(flat), k)]


# ------------------------------------------------------------------------------------------ the run
@dataclass
class Run:
    """A run directory bound to its resolved spec, with the plugins built once."""

    spec: ResolvedSpec
    store: RunStore
    workers: int = 1
    progress: bool = True
    timings: dict = field(default_factory=dict)

    def __post_init__(self):
        emb_info, _ = self.spec.plugins["embodiment"]
        if emb_info.name != "smpl":
            raise ValueError(f"the loop trains on the smpl embodiment (got {emb_info.name!r}); "
                             "evaluate robots with physmodpo track after retargeting")
        self._generators: dict[str, Any] = {}
        self._rewards = None
        self._selector = None

    # -------------------------------------------------------------- plugins
    def generator(self, which: str = "dpo"):
        """The generator copy for a branch: "dpo", "sft" or "base" (each its own weights)."""
        if which not in self._generators:
            self._generators[which] = self.build_generator()
        return self._generators[which]

    def build_generator(self):
        """A fresh generator from the spec (pretrained weights); ``training.sample_steps`` sets its DDIM steps."""
        from .registry import get_registry

        info, params = self.spec.plugins["generator"]
        if dataclasses.is_dataclass(params) and any(f.name == "sample_steps" for f in dataclasses.fields(params)):
            params = dataclasses.replace(params, sample_steps=self.spec.spec.training.sample_steps)
        return get_registry().create("generator", info.name, params)

    @property
    def rewards(self):
        if self._rewards is None:
            self._rewards = self.spec.build("rewards")
        return self._rewards

    @property
    def selector(self):
        if self._selector is None:
            self._selector = self.spec.build("selector")
        return self._selector

    def _tick(self, round_name: str, stage: str, seconds: float) -> None:
        self.timings.setdefault(round_name, {}).setdefault(stage, 0.0)
        self.timings[round_name][stage] += seconds

    # -------------------------------------------------------------- prompts
    def train_prompts(self) -> list[Condition]:
        d = self.spec.spec.data
        conds, _ = prompts_for(self.spec, d.train_split, d.n_prompts, self.spec.spec.seed + d.seed)
        if not self.store.exists("prompts.json"):
            self.store.write_json("prompts.json", [{"id": c.id, "text": c.text, "n_frames": c.n_frames,
                                                    "controlled": int(c.mask.sum()) if c.has_control else 0}
                                                   for c in conds])
        return conds

    # -------------------------------------------------------------- one round
    def round(self, r: int, conds: list[Condition]) -> dict:
        st, tr = self.store, self.spec.spec.training
        rd = f"round-{r}"
        gen = self.generator("dpo")
        k = tr.k
        # 1. sample
        t0 = time.perf_counter()
        if st.exists(rd, "samples.npz"):
            flat = st.read_motions(f"{rd}/samples.npz")
        else:
            _log(f"[{rd}] sampling {k} candidates for {len(conds)} prompts")
            gen.set_training(False)
            cands = gen.sample(conds, k, seed=self.spec.spec.seed * 1000 + r)
            flat = [m for row in cands for m in row]
            st.write_motions(f"{rd}/samples.npz", flat, info={"round": r, "k": k})
        cands = _group(flat, k)
        self._tick(rd, "sampling", time.perf_counter() - t0)
        # 2. track
        t0 = time.perf_counter()
        flat_conds = [c for c in conds for _ in range(k)]
        results = track_motions(self.spec, flat, flat_conds if self._masked_tracker() else [None] * len(flat),
                                st.path(rd, "tracks"), workers=self.workers, desc=f"[{rd}] tracking",
                                progress=self.progress)
        self._tick(rd, "tracking", time.perf_counter() - t0)
        # 3. score, 4. select
        t0 = time.perf_counter()
        if st.exists(rd, "pairs.json"):
            records = st.read_json(f"{rd}/pairs.json")["pairs"]
            stored = st.read_json(f"{rd}/scores.json")
            scores = {n: np.asarray(v) for n, v in stored["scores"].items()}
            success = np.asarray(stored["success"], bool)
        else:
            scores = score_results(self.rewards, results, flat_conds)
            success = np.array([res.success for res in results])
            st.write_json(f"{rd}/scores.json", {"k": k, "scores": scores, "success": success})
            records = select_pairs(self.selector, conds, cands, scores, success)
            st.write_json(f"{rd}/pairs.json", {"pairs": records, "prompts": len(conds),
                                               "pair_share": len(records) / max(len(conds), 1)})
        self._tick(rd, "scoring", time.perf_counter() - t0)
        pairs = pairs_from_records(records, conds, cands)
        _log(f"[{rd}] {len(pairs)} of {len(conds)} prompts gave a pair ({len(pairs) / max(len(conds), 1):.0%}); "
             f"tracker success {success.mean():.0%}")
        # 5. train PhysMoDPO and, on the same pairs, the SFT baseline
        t0 = time.perf_counter()
        hist = self._train(gen, pairs, f"{rd}/generator.safetensors", f"{rd}/history.json", tr, r, "dpo")
        self._tick(rd, "training", time.perf_counter() - t0)
        sft_hist = None
        if "sft" in self.spec.spec.evaluation.rows:
            t0 = time.perf_counter()
            sft = self.generator("sft")
            sft_hist = self._train(sft, pairs, f"{rd}/sft-generator.safetensors", f"{rd}/sft-history.json",
                                   replace(tr, dpo_weight=0.0), r, "sft")
            self._tick(rd, "training_sft", time.perf_counter() - t0)
        summary = {"round": r, "prompts": len(conds), "pairs": len(pairs),
                   "pair_share": len(pairs) / max(len(conds), 1), "tracker_success": float(success.mean()),
                   "mean_scores": {n: float(np.mean(v)) for n, v in scores.items()},
                   "winner_scores": {n: float(np.mean([p["winner_scores"][n] for p in records])) if records else None
                                     for n in scores},
                   "loser_scores": {n: float(np.mean([p["loser_scores"][n] for p in records])) if records else None
                                    for n in scores},
                   "final_train": hist[-1] if hist else None, "final_sft": sft_hist[-1] if sft_hist else None,
                   "seconds": self.timings.get(rd, {})}
        return summary

    def _masked_tracker(self) -> bool:
        info, params = self.spec.plugins["tracker"]
        return bool(getattr(params, "masked", False))

    def _train(self, gen, pairs, ckpt: str, hist_file: str, settings, r: int, branch: str) -> list[dict]:
        from .dpo import train_dpo

        st = self.store
        if st.exists(ckpt) and st.exists(hist_file):
            gen.load(str(st.path(ckpt)))
            return st.read_json(hist_file)
        if not pairs:
            _log(f"[round-{r}] no pairs: the {branch} model is unchanged this round")
            hist: list[dict] = []
        else:
            hist = train_dpo(gen, pairs, settings, seed=self.spec.spec.seed * 1000 + r, progress=self.progress,
                             desc=f"[round-{r}] {branch}")
        gen.save(str(st.path(ckpt)))
        st.write_json(hist_file, hist)
        return hist

    # -------------------------------------------------------------- all rounds
    def run(self) -> list[dict]:
        tr = self.spec.spec.training
        conds = self.train_prompts()  # (train_dpo snapshots each round's reference itself)
        summaries = []
        for r in range(1, tr.rounds + 1):
            summaries.append(self.round(r, conds))
            self.store.write_json("summary.json", {"rounds": summaries})
        return summaries


def run_loop(spec: ResolvedSpec, run_dir: str | Path, *, workers: int = 1, progress: bool = True,
             restart: bool = False) -> Run:
    """Run (or resume) every round of ``spec`` in ``run_dir``; returns the :class:`Run`."""
    import shutil

    run_dir = Path(run_dir)
    if restart and run_dir.exists():
        shutil.rmtree(run_dir)
    store = RunStore(run_dir)
    store.bind_spec(spec.to_dict())
    run = Run(spec, store, workers=workers, progress=progress)
    run.run()
    return run
