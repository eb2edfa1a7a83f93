"""The `physmodpo` command line: one typer sub-app per command group."""

from __future__ import annotations

from typing import Annotated, Optional

import typer

from . import data, demo, generate, plugins, retarget, run, spec, track, train

app = typer.Typer(
    name="physmodpo",
    help="Physics-in-the-loop preference post-training for motion generators (PhysMoDPO).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.add_typer(plugins.app, name="plugins")
app.add_typer(spec.app, name="spec")
app.add_typer(data.app, name="data")
app.add_typer(train.app, name="train")
app.command("demo")(demo.demo)
app.command("retarget")(retarget.retarget)
app.command("track")(track.track)
app.command("render")(track.render)
app.command("generate")(generate.generate)
app.command("run")(run.run)
app.command("evaluate")(run.evaluate_cmd)
app.command("ablate")(run.ablate)


def _version(value: bool) -> None:
    if value:
        from physmodpo_core import __version__

        typer.echo(f"physmodpo {__version__}")
        raise typer.Exit()


@app.callback()
def root(
    version: Annotated[Optional[bool], typer.Option("--version", callback=_version, is_eager=True,
                                                    help="Print the version and exit.")] = None,
) -> None:
    """physmodpo: make generated human motion physically executable."""


def main() -> None:
    app()


if __name__ == "__main__":
    main()
