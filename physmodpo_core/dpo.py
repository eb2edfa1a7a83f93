"""Diffusion-DPO (Wallace et al. 2024) for motion generators, with the paper's SFT term.

The loss (REFERENCE "Diffusion-DPO"), per pair b with per-sample denoising errors
e = ||x0_theta(x_t, t, C) - x0||^2 of the trained and the frozen reference model:

    z_b   = (e_theta(w_b) - e_theta(l_b)) - (e_ref(w_b) - e_ref(l_b))
    L_DPO = mean_b [ -log sigmoid(-beta/2 * z_b) ]      (mean *after* the log-sigmoid)
    L     = dpo_weight * L_DPO + lambda_SFT * L_SFT,    L_SFT = mean_b sft_error(w_b)

At initialisation (model == reference) z = 0 and L_DPO = log 2. ``dpo_weight = 0`` is
the paper's SFT baseline on the same pairs.

The trainer talks to the generator only through the :class:`~physmodpo_core.interfaces.Generator`
protocol: ``snapshot_reference``, ``draw_noise`` (once per batch, shared by winners and
losers), ``denoising_error`` (``reference=True`` under ``torch.no_grad``), ``sft_error``,
``trainable_parameters``, ``set_training``.

Choices (documented here, since neither the paper nor REFERENCE fixes them):

* Reference across rounds: ``reference="refresh"`` (default) snapshots the current
  weights at the start of every training call, i.e. each round is a fresh DPO
  fine-tuning run started from the previous round's checkpoint, which plays the role
  of "the pretrained checkpoint" of that round (the paper: "after updating the
  generator, we resample ... using the improved model"). ``reference="keep"`` snapshots
  once, on the first call of a :class:`DPOTrainer`, and keeps that original reference
  for later rounds. A ``reference`` field on :class:`TrainingSettings`, if one is
  added, is read when the argument is not given.
* Learning rate: linear warm-up from ``lr / warmup_steps`` to ``lr`` over
  ``warmup_steps`` steps, then constant (the paper names a warm-up and no decay); when
  ``max_epochs`` cuts a round short, the warm-up is cut in the same proportion (:func:`n_warmup`).
* Batches: the pairs are shuffled once per epoch (a permutation drawn from the seed)
  and read in order, so every pair is seen once per epoch; a batch that runs past the
  end of an epoch continues into the next permutation (and a batch larger than the
  number of pairs holds repeats).
* Noise: ``draw_noise`` gets a seed derived from ``(seed, step)``, and torch's global
  generator (dropout) is seeded from ``seed`` inside a forked RNG state; the same seed
  gives the same history, and the caller's RNG state is left as it was.
* No pairs: with ``steps > 0`` :func:`train_dpo` raises ``ValueError``; ``steps == 0``
  is a no-op that returns an empty history.
* Optimiser: a fresh AdamW for every training call (round), over
  ``generator.trainable_parameters(settings.train_params)``, gradients clipped to
  ``settings.grad_clip`` total norm; ``grad_norm`` in the history is the norm before clipping.
* ``dpo_weight == 0`` (the SFT baseline): the DPO term is still computed for the
  history (without gradients), so only the SFT term moves the weights.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Literal, Sequence

import numpy as np

__all__ = ["dpo_loss", "DPOTrainer", "train_dpo", "implicit_accuracy", "lr_at", "n_steps", "n_warmup"]

ReferencePolicy = Literal["refresh", "keep"]


def dpo_loss(err_w, err_l, ref_w, ref_l, beta: float) -> tuple[Any, dict[str, float]]:
    """Diffusion-DPO loss from per-sample errors (tensors of shape (B,)).

    Returns ``(loss, stats)``: the scalar loss ``mean(-log sigmoid(-beta/2 * z))`` (a
    differentiable tensor; gradients flow into ``err_w`` and ``err_l``, the reference
    errors are detached) and plain-float stats: ``acc`` (share of pairs with z < 0, the
    implicit preference accuracy), ``margin`` (mean implicit reward margin
    ``-beta/2 * z``), ``z`` (mean z), ``err_w`` / ``err_l`` (mean errors of the trained
    model), ``ref_w`` / ``ref_l``.
    """
    import torch
    import torch.nn.functional as F

    if not (isinstance(beta, (int, float)) and math.isfinite(beta) and beta > 0):
        raise ValueError(f"beta must be a positive number, got {beta!r}")
    tensors = [torch.as_tensor(x) for x in (err_w, err_l, ref_w, ref_l)]
    shapes = {tuple(t.shape) for t in tensors}
    if len(shapes) != 1 or len(next(iter(shapes))) != 1 or next(iter(shapes))[0] == 0:
        got = [tuple(t.shape) for t in tensors]
        raise ValueError(f"dpo_loss needs four error vectors of one shape (B,), B > 0; got {got}")
    ew, el, rw, rl = tensors
    rw, rl = rw.detach(), rl.detach()
    z = (ew - el) - (rw - rl)
    loss = -F.logsigmoid(-0.5 * beta * z).mean()
    with torch.no_grad():
        zd = z.detach().double()
        stats = {
            "acc": float((zd < 0).double().mean()),
            "margin": float((-0.5 * beta * zd).mean()),
            "z": float(zd.mean()),
            "err_w": float(ew.detach().double().mean()),
            "err_l": float(el.detach().double().mean()),
            "ref_w": float(rw.double().mean()),
            "ref_l": float(rl.double().mean()),
        }
    return loss, stats


def n_steps(settings, n_pairs: int) -> int:
    """Optimiser steps of a round: ``settings.steps``, capped at ``max_epochs`` passes over ``n_pairs``.

    With tens of pairs instead of the paper's thousands, a fixed 300 steps of 16 is hundreds of
    passes over each pair, and the DPO term then drives the losers' error up until sampling
    collapses (measured on both protocols); the cap keeps the passes, not the steps, fixed.
    """
    import math

    cap = float(getattr(settings, "max_epochs", 0.0) or 0.0)
    if cap <= 0 or n_pairs <= 0:
        return int(settings.steps)
    return int(min(settings.steps, max(1, math.ceil(cap * n_pairs / settings.batch_size))))


def n_warmup(settings, n_pairs: int) -> int:
    """Warm-up steps of a round: ``settings.warmup_steps``, scaled down with the steps when
    ``max_epochs`` caps them, so that the warm-up stays the same share of the round.

    (Unscaled, a 300-step round with 30 warm-up steps capped at 21 steps never reached its
    learning rate: it ended at 7e-6 of 1e-5.)
    """
    import math

    steps = n_steps(settings, n_pairs)
    if steps >= settings.steps or settings.steps <= 0:
        return int(settings.warmup_steps)
    return int(math.ceil(settings.warmup_steps * steps / settings.steps))


def lr_at(step: int, lr: float, warmup_steps: int) -> float:
    """Learning rate of optimiser step ``step`` (0-based): linear warm-up, then constant."""
    if warmup_steps <= 0:
        return float(lr)
    return float(lr) * min(1.0, (step + 1) / warmup_steps)


def _step_seed(seed: int, step: int, stream: int) -> int:
    return int(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(step), int(stream)]).generate_state(1)[0])


class _BatchStream:
    """Pair indices, batch after batch: one seeded permutation per epoch, read in order."""

    def __init__(self, n: int, seed: int) -> None:
        self.n = n
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, 0x5EED]))
        self.buf: list[int] = []

    def next(self, size: int) -> list[int]:
        while len(self.buf) < size:
            self.buf.extend(int(i) for i in self.rng.permutation(self.n))
        out, self.buf = self.buf[:size], self.buf[size:]
        return out


class DPOTrainer:
    """Runs DPO (+ SFT) fine-tuning rounds on a generator; holds the reference policy across rounds."""

    def __init__(self, generator, settings, *, reference: ReferencePolicy | None = None) -> None:
        self.generator = generator
        self.settings = settings
        policy = reference if reference is not None else getattr(settings, "reference", "refresh")
        if policy not in ("refresh", "keep"):
            raise ValueError(f"reference must be 'refresh' or 'keep', got {policy!r}")
        self.reference: ReferencePolicy = policy
        self.rounds = 0
        self._has_reference = False

    def _errors(self, pairs: Sequence, timesteps, noise, *, grad_dpo: bool, want_sft: bool):
        import torch

        g = self.generator
        winners = [p.winner for p in pairs]
        losers = [p.loser for p in pairs]
        conds = [p.condition for p in pairs]
        with torch.no_grad():
            ref_w = g.denoising_error(winners, conds, timesteps, noise, reference=True)
            ref_l = g.denoising_error(losers, conds, timesteps, noise, reference=True)
        ctx = torch.enable_grad() if grad_dpo else torch.no_grad()
        with ctx:
            err_w = g.denoising_error(winners, conds, timesteps, noise, reference=False)
            err_l = g.denoising_error(losers, conds, timesteps, noise, reference=False)
        sft = g.sft_error(winners, conds, timesteps, noise) if want_sft else None
        return err_w, err_l, ref_w, ref_l, sft

    def train(self, pairs: Sequence, *, seed: int, progress: bool = True,
              log: Callable[[dict], None] | None = None, desc: str | None = None) -> list[dict]:
        """One round of ``settings.steps`` optimiser steps on ``pairs`` (at most ``settings.max_epochs``
        passes over them, when that is set); returns the per-step history.

        Each history entry: ``step, loss, dpo, sft, acc, margin, z, err_w, err_l, lr, grad_norm``.
        """
        import torch
        from tqdm.auto import tqdm

        s = self.settings
        pairs = list(pairs)
        if s.steps == 0:
            return []
        if not pairs:
            raise ValueError("train_dpo: no preference pairs to train on (every condition gave none); "
                             "lower the selector's margins/threshold or sample more candidates")
        dpo_w = float(getattr(s, "dpo_weight", 1.0))
        lam = float(s.lambda_sft)
        if dpo_w < 0:
            raise ValueError(f"dpo_weight must be >= 0, got {dpo_w}")
        if dpo_w == 0 and lam == 0:
            raise ValueError("dpo_weight and lambda_sft are both 0: nothing to train")
        g = self.generator
        if self.reference == "refresh" or not self._has_reference:
            g.snapshot_reference()
            self._has_reference = True
        params = [p for p in g.trainable_parameters(s.train_params) if p.requires_grad]
        if not params:
            raise ValueError(f"generator {getattr(g, 'name', '?')}: parameter group {s.train_params!r} "
                             f"has no trainable parameters")
        warmup = n_warmup(s, len(pairs))
        opt = torch.optim.AdamW(params, lr=lr_at(0, s.lr, warmup), weight_decay=s.weight_decay)
        stream = _BatchStream(len(pairs), seed)
        history: list[dict] = []
        g.set_training(True)
        # dropout and any other use of torch's global generator draw from a stream seeded here,
        # inside a forked RNG state, so that a seed gives one history and the caller's state is kept
        rng_ctx = torch.random.fork_rng(devices=[])
        rng_ctx.__enter__()
        try:
            torch.manual_seed(_step_seed(seed, 0, 3))
            bar = tqdm(range(n_steps(s, len(pairs))), desc=desc or f"dpo round {self.rounds + 1}", disable=not progress, leave=False)
            for step in bar:
                lr = lr_at(step, s.lr, warmup)
                for group in opt.param_groups:
                    group["lr"] = lr
                batch = [pairs[i] for i in stream.next(s.batch_size)]
                winners = [p.winner for p in batch]
                conds = [p.condition for p in batch]
                timesteps, noise = g.draw_noise(winners, conds, _step_seed(seed, step, 1))
                err_w, err_l, ref_w, ref_l, sft = self._errors(batch, timesteps, noise, grad_dpo=dpo_w > 0,
                                                               want_sft=lam > 0)
                l_dpo, st = dpo_loss(err_w, err_l, ref_w, ref_l, s.beta)
                l_sft = sft.mean() if sft is not None else torch.zeros(())
                loss = (dpo_w * l_dpo if dpo_w > 0 else 0.0) + (lam * l_sft if lam > 0 else 0.0)
                if not torch.isfinite(torch.as_tensor(loss)):
                    raise ValueError(f"train_dpo: the loss became non-finite at step {step} "
                                     f"(dpo {float(l_dpo):.4g}, sft {float(l_sft):.4g}); lower lr or beta")
                opt.zero_grad(set_to_none=True)
                loss.backward()
                gn = float(torch.nn.utils.clip_grad_norm_(params, s.grad_clip))
                opt.step()
                rec = {"step": step, "loss": float(loss.detach()), "dpo": float(l_dpo.detach()),
                       "sft": float(l_sft.detach()), "acc": st["acc"], "margin": st["margin"], "z": st["z"],
                       "err_w": st["err_w"], "err_l": st["err_l"], "lr": lr, "grad_norm": gn}
                history.append(rec)
                if log is not None:
                    log(rec)
                if progress:
                    bar.set_postfix(loss=f"{rec['loss']:.4f}", acc=f"{rec['acc']:.2f}")
        finally:
            g.set_training(False)
            rng_ctx.__exit__(None, None, None)
        self.rounds += 1
        return history


def train_dpo(generator, pairs: Sequence, settings, *, seed: int, progress: bool = True,
              log: Callable[[dict], None] | None = None, reference: ReferencePolicy | None = None,
              desc: str | None = None) -> list[dict]:
    """One DPO (+ SFT) fine-tuning run of ``settings.steps`` steps on ``pairs``; returns the history.

    The reference is snapshotted at the start (a one-shot run always takes it from the
    current weights); use one :class:`DPOTrainer` across rounds for ``reference="keep"``.
    """
    return DPOTrainer(generator, settings, reference=reference).train(pairs, seed=seed, progress=progress, log=log,
                                                                         desc=desc)


def implicit_accuracy(generator, pairs: Sequence, *, beta: float, seed: int, batch_size: int = 16,
                      draws: int = 1) -> dict[str, float]:
    """DPO statistics of the current model against its reference on ``pairs`` (no gradients).

    Every pair is evaluated ``draws`` times with noise from ``seed``; returns the mean
    ``loss``, ``acc`` (share of z < 0), ``margin`` and ``z`` over all evaluations.
    """
    import torch

    pairs = list(pairs)
    if not pairs:
        raise ValueError("implicit_accuracy: no pairs")
    acc = loss = margin = z = 0.0
    n = 0
    with torch.no_grad():
        for d in range(draws):
            for start in range(0, len(pairs), batch_size):
                b = pairs[start:start + batch_size]
                w, lo, c = [p.winner for p in b], [p.loser for p in b], [p.condition for p in b]
                t, eps = generator.draw_noise(w, c, _step_seed(seed, d * 100003 + start, 2))
                ew = generator.denoising_error(w, c, t, eps, reference=False)
                el = generator.denoising_error(lo, c, t, eps, reference=False)
                rw = generator.denoising_error(w, c, t, eps, reference=True)
                rl = generator.denoising_error(lo, c, t, eps, reference=True)
                l_, st = dpo_loss(ew, el, rw, rl, beta)
                k = len(b)
                acc += st["acc"] * k
                margin += st["margin"] * k
                z += st["z"] * k
                loss += float(l_) * k
                n += k
    return {"loss": loss / n, "acc": acc / n, "margin": margin / n, "z": z / n}
