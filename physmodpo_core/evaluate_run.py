"""Evaluation after tracking (paper, section 4): one table, every row measured on the tracked X'.

Rows, all on the same prompts of the evaluation split and the same sampling seed:

* ``real``: the real clips, tracked (the paper's "real after simulation");
* ``baseline``: physics only, the masked tracker given nothing but the control targets
  (the MaskedMimic role): it starts from a standing pose and follows the controlled
  joints while keeping balance; only for prompts with spatial control;
* ``base``: the pretrained generator;
* ``sft``: the generator fine-tuned on the same pairs with the DPO weight at zero;
* ``physmodpo-r1`` ... ``physmodpo-rN``: PhysMoDPO after each round (the last is also
  called ``physmodpo``).

Metrics come from :mod:`physmodpo_core.evaluation` with the *judge* evaluator, which is
never the model behind the m2t reward. Outputs under ``<run>/eval/``: per row
``samples.npz``, ``tracks/`` and ``metrics.json``; ``table.md``, ``table.json``,
``plots/*.png`` and ``videos/*.mp4`` (the same prompts before and after).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from .loop import Run, prompts_for, track_motions
from .types import Condition, Motion

__all__ = ["COLUMNS", "evaluate_run", "format_table", "standing_reference"]

#: (key in a metrics row, column header, format)
COLUMNS = [
    ("success", "Success", "{:.2f}"),
    ("FID", "FID", "{:.3f}"),
    ("R@1", "R@1", "{:.3f}"),
    ("R@2", "R@2", "{:.3f}"),
    ("R@3", "R@3", "{:.3f}"),
    ("MM-Dist", "MM-Dist", "{:.3f}"),
    ("M2T", "M2T", "{:.3f}"),
    ("Diversity", "Div.", "{:.3f}"),
    ("Jerk", "Jerk", "{:.1f}"),
    ("Skating", "Skate", "{:.3f}"),
    ("Err", "Err", "{:.4f}"),
    ("Traj err 0.2", "Traj 0.2", "{:.3f}"),
    ("Traj err 0.5", "Traj 0.5", "{:.3f}"),
    ("track_error", "Track cm", "{:.1f}"),
]


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def standing_reference(condition: Condition, pose: Motion) -> Motion:
    """A still standing reference of ``condition.n_frames`` for the physics-only baseline.

    ``pose`` gives the posture (its first frame); it is placed on the floor where the
    earliest controlled targets are (their horizontal centroid), facing its own way.
    """
    root = pose.root_pos[0].copy()
    rot = pose.rotations[0]
    if condition.has_control:
        first = int(np.nonzero(condition.mask.any(1))[0][0])
        xy = condition.targets[first][condition.mask[first]][:, :2].mean(0)
        root[:2] = xy
    n = condition.n_frames
    return pose.replace(root_pos=np.repeat(root[None], n, 0), rotations=np.repeat(rot[None], n, 0),
                        name=f"standing-{condition.id}", meta={"condition": condition.id}, extras={})


def _standing_pose(run: Run) -> Motion:
    """The most still first frame among the training clips: a natural standing posture."""
    from .loop import _split_motions

    d = run.spec.spec.data
    motions = _split_motions(d.dataset, d.train_split)
    speed = [np.abs(np.diff(m.positions[:5], axis=0)).sum() if m.n_frames > 1 else 0.0 for m in motions]
    return motions[int(np.argmin(speed))].slice(0, 1)


def _hover_name(tracker_name: str) -> str:
    if tracker_name.endswith("-hover"):
        return tracker_name
    sim = tracker_name.split("-")[0]
    return f"{sim}-hover"


def _row_names(run: Run, conds: Sequence[Condition]) -> list[str]:
    rows = list(run.spec.spec.evaluation.rows)
    out = []
    rounds = run.spec.spec.training.rounds
    for r in rows:
        if r == "baseline" and not any(c.has_control for c in conds):
            continue
        if r == "physmodpo":
            out += [f"physmodpo-r{i}" for i in range(1, rounds + 1)]
        elif r == "sft" and rounds == 0:
            continue
        else:
            out.append(r)
    return out


def _checkpoint_for(run: Run, row: str) -> str | None:
    rounds = run.spec.spec.training.rounds
    if row == "base":
        return None
    if row == "sft":
        return f"round-{rounds}/sft-generator.safetensors"
    if row.startswith("physmodpo-r"):
        return f"round-{int(row.split('-r')[1])}/generator.safetensors"
    raise ValueError(row)


def _row_motions(run: Run, row: str, conds: list[Condition], real: list[Motion]) -> list[Motion]:
    st = run.store
    rel = f"eval/{row}/samples.npz"
    if row == "real":
        return real
    if st.exists(rel):
        return st.read_motions(rel)
    if row == "baseline":
        pose = _standing_pose(run)
        motions = [standing_reference(c, pose) for c in conds]
    else:
        ckpt = _checkpoint_for(run, row)
        if ckpt is None:
            gen = run.build_generator()  # the pretrained weights
            run._generators["eval"] = gen
        else:
            if not st.exists(ckpt):
                raise ValueError(f"{st.path(ckpt)}: missing; run the rounds first (physmodpo run)")
            gen = run.generator("eval")
            gen.load(str(st.path(ckpt)))
        gen.set_training(False)
        _log(f"[eval] sampling {row}")
        seed = run.spec.spec.evaluation.seed + 7919
        motions = [row_[0] for row_ in gen.sample(conds, 1, seed=seed)]
    st.write_motions(rel, motions, info={"row": row})
    return motions


def evaluate_run(run: Run, *, videos: int | None = None) -> dict[str, dict]:
    """Compute (or reuse) every row; write the table, plots and videos; return row -> metrics."""
    from .evaluation import evaluate_tracked
    from .evaluator import load_evaluator

    st = run.store
    ev = run.spec.spec.evaluation
    conds, real = prompts_for(run.spec, ev.split, ev.n_prompts, run.spec.spec.seed + ev.seed + 1)
    judge = load_evaluator("judge")
    real_emb = judge.encode_motions(real)
    rows: dict[str, dict] = {}
    tracked: dict[str, list] = {}
    for row in _row_names(run, conds):
        if st.exists(f"eval/{row}/metrics.json"):
            rows[row] = st.read_json(f"eval/{row}/metrics.json")
            continue
        motions = _row_motions(run, row, conds, real)
        base_name = run.spec.plugins["tracker"][0].name
        name = _hover_name(base_name) if row == "baseline" else None
        results = track_motions(run.spec, motions, conds if row == "baseline" else [None] * len(motions),
                                st.path("eval", row, "tracks"), workers=run.workers, tracker_name=name,
                                desc=f"[eval] tracking {row}", progress=run.progress)
        tracked[row] = results
        metrics = evaluate_tracked(results, conds, judge, real_emb, batch_size=ev.batch_size,
                                   diversity_pairs=ev.diversity_pairs, success_threshold=ev.success_threshold,
                                   seed=ev.seed)
        metrics = {k: (float(v) if isinstance(v, (int, float, np.floating, np.integer)) else v)
                   for k, v in metrics.items()}
        st.write_json(f"eval/{row}/metrics.json", metrics)
        rows[row] = metrics
    last = f"physmodpo-r{run.spec.spec.training.rounds}"
    table = dict(rows)
    st.write_json("eval/table.json", {"rows": table, "final": last if last in rows else None,
                                      "prompts": len(conds), "split": ev.split})
    st.write_text("eval/table.md", format_table(table) + "\n")
    try:
        _plots(run)
    except Exception as e:  # plots are a view; never lose the table to them
        _log(f"[eval] plots skipped: {type(e).__name__}: {e}")
    n_vid = ev.videos if videos is None else videos
    if n_vid:
        try:
            _videos(run, conds, n_vid, last)
        except Exception as e:
            _log(f"[eval] videos skipped: {type(e).__name__}: {e}")
    return rows


def format_table(rows: dict[str, dict], columns=COLUMNS) -> str:
    """A markdown table: one line per row, the metrics of :data:`COLUMNS` that any row has."""
    cols = [c for c in columns if any(c[0] in r and r[c[0]] is not None for r in rows.values())]
    head = "| row | " + " | ".join(c[1] for c in cols) + " |"
    sep = "|---|" + "|".join("---:" for _ in cols) + "|"
    lines = [head, sep]
    for name, r in rows.items():
        vals = []
        for key, _, fmt in cols:
            v = r.get(key)
            vals.append("–" if v is None or (isinstance(v, float) and not np.isfinite(v)) else fmt.format(v))
        lines.append(f"| {name} | " + " | ".join(vals) + " |")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------ views
def _plots(run: Run) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    st = run.store
    rounds = run.spec.spec.training.rounds
    out = st.path("eval", "plots")
    out.mkdir(parents=True, exist_ok=True)
    # reward distributions of winners and losers, per round
    names = [r.name for r in run.rewards]
    if rounds and names:
        fig, axes = plt.subplots(rounds, len(names), figsize=(3.2 * len(names), 2.6 * rounds), squeeze=False)
        for r in range(1, rounds + 1):
            rec = st.read_json(f"round-{r}/pairs.json")["pairs"] if st.exists(f"round-{r}", "pairs.json") else []
            for j, n in enumerate(names):
                ax = axes[r - 1][j]
                w = [p["winner_scores"][n] for p in rec]
                lo = [p["loser_scores"][n] for p in rec]
                if w:
                    bins = np.histogram_bin_edges(np.r_[w, lo], bins=12)
                    ax.hist(lo, bins=bins, alpha=0.6, label="loser", color="tab:red")
                    ax.hist(w, bins=bins, alpha=0.6, label="winner", color="tab:green")
                ax.set_title(f"round {r}: {n}", fontsize=9)
                if r == 1 and j == 0 and w:
                    ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(_tmp_png(out / "rewards.png"))
        plt.close(fig)
        _commit_png(out / "rewards.png")
    # training curves
    fig, axes = plt.subplots(1, 3, figsize=(12, 3))
    offset = 0
    for r in range(1, rounds + 1):
        for branch, style in (("history", "-"), ("sft-history", "--")):
            rel = f"round-{r}/{branch}.json"
            if not st.exists(rel):
                continue
            h = st.read_json(rel)
            if not h:
                continue
            x = offset + np.arange(len(h))
            lab = f"{'dpo' if branch == 'history' else 'sft'} r{r}"
            for ax, key in zip(axes, ("loss", "acc", "margin")):
                ax.plot(x, [s.get(key, np.nan) for s in h], style, label=lab)
                ax.set_title(key)
        hd = st.read_json(f"round-{r}/history.json") if st.exists(f"round-{r}", "history.json") else []
        offset += len(hd)
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(_tmp_png(out / "training.png"))
    plt.close(fig)
    _commit_png(out / "training.png")


def _tmp_png(path: Path) -> Path:
    return path.with_name(f".{path.stem}.tmp.png")


def _commit_png(path: Path) -> None:
    import os

    os.replace(_tmp_png(path), path)


def _videos(run: Run, conds: Sequence[Condition], n: int, last: str) -> None:
    """Side by side for the first ``n`` prompts: base tracked, PhysMoDPO tracked (after every round)."""
    from .render import render_motions
    from .trackio import load_track_result

    st = run.store
    emb = run.spec.build("embodiment")
    rows = [r for r in ("base", last) if st.exists("eval", r, "tracks")]
    if len(rows) < 1:
        return
    out = st.path("eval", "videos")
    out.mkdir(parents=True, exist_ok=True)
    for i in range(min(n, len(conds))):
        motions = []
        for r in rows:
            files = sorted(st.path("eval", r, "tracks").glob("*.npz"))
            if i < len(files):
                motions.append(load_track_result(files[i]).motion)
        if motions:
            safe = "".join(ch if ch.isalnum() else "_" for ch in conds[i].id)[:40]
            render_motions(emb, motions, out / f"{i:02d}_{safe}_{'_vs_'.join(rows)}.mp4")
