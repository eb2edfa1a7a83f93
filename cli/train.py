"""``physmodpo train``: train the models the loop needs (generators, evaluators) from scratch.

Each command lives in its own module; this one only gathers them.
"""

from __future__ import annotations

import typer

from . import train_evaluator, train_generator, train_tae

app = typer.Typer(help="Train generators and text-motion evaluators on the embedded data set.",
                  no_args_is_help=True)
app.command("generator")(train_generator.generator)
app.command("evaluator")(train_evaluator.evaluator)
app.command("tae")(train_tae.tae)
