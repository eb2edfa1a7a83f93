"""``physmodpo generate``: sample motions from a generator for a caption, optionally streaming.

    physmodpo generate "a person walks forward" --out out/walk.npz --video out/walk.mp4
    physmodpo generate "a person walks forward" --stream --new-text "a person waves" --switch-at 90

``--stream`` (generators with a ``stream`` method, e.g. ``motionstreamer``) prints each chunk
of frames as soon as it is decoded (frame range, seconds since the start, pelvis position), so
the first frames appear long before the motion is done; ``--new-text`` takes over from frame
``--switch-at``. Without ``--stream`` the generator's batched ``sample`` draws ``--k``
candidates. ``--out`` writes a motion data set (``.npz``), ``--video`` renders them side by side.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Annotated, Optional

import typer

from .common import CLIError, domain_errors


@domain_errors
def generate(
    text: Annotated[str, typer.Argument(help="The caption.")],
    generator: Annotated[str, typer.Option("--generator", "-g", help="Generator plugin.")] = "motionstreamer",
    frames: Annotated[Optional[int], typer.Option("--frames", min=1, help="Length in frames at 30 fps "
                                                  "(streaming: default = until the model stops).")] = None,
    k: Annotated[int, typer.Option("--k", min=1, help="Candidates (without --stream).")] = 1,
    seed: Annotated[int, typer.Option("--seed", help="Sampling seed.")] = 0,
    stream: Annotated[bool, typer.Option("--stream", help="Stream frames as they are generated.")] = False,
    new_text: Annotated[Optional[str], typer.Option("--new-text", help="Streaming: a caption that takes over.")] = None,
    switch_at: Annotated[Optional[int], typer.Option("--switch-at", min=0, help="Frame where --new-text starts.")] = None,
    out: Annotated[Optional[Path], typer.Option("--out", help="Write the motion(s) to this .npz.")] = None,
    video: Annotated[Optional[Path], typer.Option("--video", help="Render to this .mp4 or .gif.")] = None,
) -> None:
    """Generate motion for TEXT; with --stream, print frames while they are generated."""
    from physmodpo_core.registry import get_registry
    from physmodpo_core.types import Condition

    if out is not None and out.suffix != ".npz":
        raise CLIError(f"{out}: --out must end in .npz")
    if video is not None and video.suffix.lower() not in (".mp4", ".gif"):
        raise CLIError(f"{video}: --video must end in .mp4 or .gif")
    if (new_text is None) != (switch_at is None):
        raise CLIError("--new-text and --switch-at come together")
    if new_text is not None and not stream:
        raise CLIError("--new-text needs --stream")
    gen = get_registry().create("generator", generator, {})
    gen.set_training(False)
    if stream:
        if not hasattr(gen, "stream"):
            raise CLIError(f"generator {generator!r} cannot stream; try --generator motionstreamer")
        motions = [_stream(gen, text, seed, frames, new_text, switch_at)]
    else:
        if frames is None:
            frames = 120
        t0 = time.perf_counter()
        motions = gen.sample([Condition(text, frames, id="prompt")], k, seed=seed)[0]
        typer.echo(f"{len(motions)} motion(s) of {frames} frames in {time.perf_counter() - t0:.1f} s", err=True)
    if out is not None:
        from physmodpo_core.data.dataset import save_motions

        out.parent.mkdir(parents=True, exist_ok=True)
        save_motions(out, [m.replace(meta=dict(m.meta, caption=text)) for m in motions], allow_float16=False)
        typer.echo(f"wrote {out}")
    if video is not None:
        from physmodpo_core.render import render_motions

        emb = get_registry().create("embodiment", "smpl", {})
        video.parent.mkdir(parents=True, exist_ok=True)
        render_motions(emb, motions, video)
        typer.echo(f"wrote {video}")


def _stream(gen, text, seed, frames, new_text, switch_at):
    import numpy as np

    from physmodpo_core.types import Motion

    t0 = time.perf_counter()
    chunks = []
    first = None
    for chunk in gen.stream(text, seed, n_frames=frames, new_text=new_text, new_text_at=switch_at):
        now = time.perf_counter() - t0
        first = now if first is None else first
        start = int(chunk.meta.get("start", sum(c.n_frames for c in chunks)))
        p = chunk.root_pos[-1]
        typer.echo(f"frames {start:4d}-{start + chunk.n_frames - 1:4d}  t={now * 1000:7.0f} ms  "
                   f"pelvis ({p[0]:+.2f}, {p[1]:+.2f}, {p[2]:.2f})  {chunk.meta.get('text', text)!r}")
        sys.stdout.flush()
        chunks.append(chunk)
    if not chunks:
        raise CLIError("the generator streamed no frames")
    total = time.perf_counter() - t0
    n = sum(c.n_frames for c in chunks)
    typer.echo(f"{n} frames in {total:.2f} s ({n / total:.0f} fps, {n / total / 30:.1f}x real time); "
               f"first frame after {first * 1000:.0f} ms", err=True)
    c0 = chunks[0]
    return Motion(c0.skeleton, c0.fps, np.concatenate([c.root_pos for c in chunks]),
                  np.concatenate([c.rotations for c in chunks]), name="stream", meta={"text": text})
