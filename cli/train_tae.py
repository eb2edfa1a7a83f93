"""``physmodpo train tae``: train the causal temporal autoencoder behind the ``motionstreamer`` generator.

Trains on random windows of the embedded train split, then (``--smooth-steps``) fine-tunes the
decoder alone with joint velocity and acceleration terms (the encoder, hence the latents, stay
as they are), writes ``tae.safetensors`` + ``tae.json``
atomically (default: the shipped ``physmodpo_data/models/tae.safetensors``) and prints the test-split
joint-position reconstruction error (global, and root-relative). The defaults are the settings of the
shipped checkpoint. A new TAE changes the latents: retrain ``motionstreamer`` after it
(``physmodpo train generator configs/train-motionstreamer.yaml``); a motionstreamer checkpoint
carries its own copy of the TAE it was trained with, so an existing one keeps working.

Bad input: one ``error: ...`` line, exit code 2, nothing written.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .common import CLIError, domain_errors


@domain_errors
def tae(
    out: Optional[Path] = typer.Option(None, "--out", help="Checkpoint path (.safetensors; default: the shipped data/models/tae.safetensors)."),
    steps: int = typer.Option(1400, "--steps", help="Optimiser steps."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    batch_size: int = typer.Option(24, "--batch-size", help="Windows per step."),
    window: int = typer.Option(64, "--window", help="Frames per training window (a multiple of 4)."),
    lr: float = typer.Option(1e-3, "--lr", help="Peak learning rate (warm-up, then cosine decay)."),
    width: int = typer.Option(128, "--width", help="Convolution channels."),
    max_minutes: Optional[float] = typer.Option(None, "--max-minutes", help="Stop training after this many minutes."),
    smooth_steps: int = typer.Option(700, "--smooth-steps", help="Then fine-tune the decoder alone for smooth output "
                                     "(joint velocity and acceleration terms) for this many steps; 0 = skip."),
    threads: int = typer.Option(1, "--threads", help="Torch threads."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
) -> None:
    """Train the causal temporal autoencoder (16-d latents, 4x downsampling) on the embedded train split."""
    from physmodpo_plugins.generators._tae import default_tae_path, finetune_decoder, train_tae

    target = Path(out) if out is not None else default_tae_path()
    if target.is_dir():
        raise CLIError(f"{target}: is a folder; give the checkpoint file name (e.g. {target / 'tae.safetensors'})")
    if target.suffix != ".safetensors":
        raise CLIError(f"{target}: the checkpoint must end in .safetensors")
    for name, v in (("--steps", steps), ("--batch-size", batch_size), ("--width", width), ("--threads", threads)):
        if v < 1:
            raise CLIError(f"{name} must be >= 1, got {v}")
    if smooth_steps < 0:
        raise CLIError(f"--smooth-steps must be >= 0, got {smooth_steps}")
    if max_minutes is not None and max_minutes <= 0:
        raise CLIError(f"--max-minutes must be > 0, got {max_minutes}")
    res = train_tae(target, steps=steps, seed=seed, batch_size=batch_size, window=window, lr=lr, width=width,
                    max_minutes=max_minutes, threads=threads, progress=progress)
    steps_text = f"{res['steps']} steps in {res['seconds']:.0f} s"
    if smooth_steps > 0:
        ft = finetune_decoder(res["path"], res["path"], steps=smooth_steps, progress=progress)
        steps_text += f" + {ft['steps']} decoder steps in {ft['seconds']:.0f} s"
        res = dict(res, test=ft["test"])
    t = res["test"]
    typer.echo(f"wrote {res['path']}", err=True)
    typer.echo(f"TAE: {res['parameters']} parameters, {steps_text}; test split "
               f"({t['clips']} clips): mean per-joint position error {t['mpjpe_m'] * 100:.2f} cm "
               f"(95th percentile {t['p95_m'] * 100:.2f} cm; root-relative {t['root_relative_mpjpe_m'] * 100:.2f} cm), "
               f"feature RMSE {t['feature_rmse']:.4f}")
