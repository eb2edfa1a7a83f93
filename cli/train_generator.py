"""``physmodpo train generator SPEC``: train a generator from scratch on the embedded data set.

The spec is an ordinary YAML spec (configs/train-omnicontrol.yaml) read for three things:
the ``generator`` slot (which plugin, its params: ``checkpoint: none`` trains from an
untrained initialisation, a checkpoint path continues from it), ``data`` (``dataset``,
``train_split``, ``max_frames``) and ``training`` (``lr``, ``weight_decay``,
``batch_size``, ``steps``, ``warmup_steps``, ``grad_clip``). The generator must offer
``pretrain`` (``omnicontrol`` does). The checkpoint (.safetensors + .json) is written
atomically to ``--out`` every ``--checkpoint-every`` steps and at the end; with
``--resume`` an interrupted run continues from its last checkpoint.

Bad input: one ``error: ...`` line, exit code 2, nothing written.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from .common import CLIError, domain_errors


def _motions(data):
    from physmodpo_core.data.dataset import load_default, load_motions

    if data.dataset == "default":
        motions = load_default(split=data.train_split)
    else:
        path = Path(data.dataset)
        if not path.is_file():
            raise CLIError(f"{path}: no such motions file")
        motions = load_motions(path, split=data.train_split)
    if not motions:
        raise CLIError(f"no motions in split {data.train_split!r} of {data.dataset}")
    return motions


@domain_errors
def generator(
    spec: Annotated[Path, typer.Argument(help="YAML spec with a generator slot, data and training settings")],
    out: Annotated[Optional[Path], typer.Option(help="checkpoint to write (.safetensors; default runs/<spec name>/<generator>.safetensors)")] = None,
    steps: Annotated[Optional[int], typer.Option(help="override training.steps")] = None,
    batch_size: Annotated[Optional[int], typer.Option(help="override training.batch_size")] = None,
    min_frames: Annotated[int, typer.Option(help="shortest training window, frames")] = 40,
    checkpoint_every: Annotated[int, typer.Option(help="save every N steps")] = 200,
    max_minutes: Annotated[float, typer.Option(help="stop and save after this many minutes (0 = no limit)")] = 0.0,
    resume: Annotated[bool, typer.Option(help="continue an interrupted run from --out")] = False,
    threads: Annotated[int, typer.Option(help="torch CPU threads (0 = torch's default)")] = 0,
    quiet: Annotated[bool, typer.Option(help="no progress bar")] = False,
) -> None:
    """Train a generator (e.g. omnicontrol) from scratch and write its checkpoint."""
    from physmodpo_core.registry import get_registry
    from physmodpo_core.spec import load_spec

    s = load_spec(spec)
    slot = s.slots.get("generator")
    if slot is None:
        raise CLIError(f"{spec}: the spec has no generator slot")
    if steps is not None and steps < 1:
        raise CLIError(f"--steps must be >= 1, got {steps}")
    if batch_size is not None and batch_size < 1:
        raise CLIError(f"--batch-size must be >= 1, got {batch_size}")
    if max_minutes < 0 or checkpoint_every < 1:
        raise CLIError("--max-minutes must be >= 0 and --checkpoint-every >= 1")
    out = out or Path("runs") / s.name / f"{slot.name}.safetensors"
    if out.suffix != ".safetensors":
        raise CLIError(f"--out must end in .safetensors, got {out}")
    if resume and not out.is_file():
        raise CLIError(f"--resume: {out} does not exist")
    import torch

    if threads > 0:
        torch.set_num_threads(threads)
    reg = get_registry()
    gen = reg.create("generator", slot.name, slot.params, where=str(spec))
    if not hasattr(gen, "pretrain"):
        raise CLIError(f"generator {slot.name!r} cannot be trained by this command (it has no pretrain)")
    from physmodpo_plugins.generators._train import PretrainSettings

    t = s.training
    settings = PretrainSettings(steps=steps or t.steps, batch_size=batch_size or t.batch_size, lr=t.lr,
                                weight_decay=t.weight_decay, warmup_steps=t.warmup_steps, grad_clip=t.grad_clip,
                                min_frames=min_frames, max_frames=s.data.max_frames,
                                checkpoint_every=checkpoint_every, max_seconds=max_minutes * 60.0, seed=s.seed)
    motions = _motions(s.data)
    rec = gen.pretrain(motions, settings, str(out), resume=resume, progress=not quiet)
    typer.echo(f"wrote {out} ({rec['steps']}/{rec['planned_steps']} steps, {rec['seconds']:.0f} s, "
               f"final loss {rec['final_loss']:.4f})")
