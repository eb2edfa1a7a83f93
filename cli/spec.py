"""`physmodpo spec ...`: validate and show run specs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
import yaml

from .common import domain_errors

app = typer.Typer(help="Validate and show YAML run specs.", no_args_is_help=True)


@app.command("validate")
@domain_errors
def validate(file: Annotated[Path, typer.Argument(help="Spec file.")]) -> None:
    """Check a spec's structure, plugin names and params."""
    from physmodpo_core.spec import load_spec, resolve_spec

    resolved = resolve_spec(load_spec(file))
    n = sum(1 for _ in resolved.spec.iter_slots())
    typer.echo(f"{file}: ok ({n} plugins)")


@app.command("show")
@domain_errors
def show(
    file: Annotated[Path, typer.Argument(help="Spec file.")],
    as_json: Annotated[bool, typer.Option("--json", help="JSON instead of YAML.")] = False,
) -> None:
    """Print the resolved spec: every default filled in, with plugin versions."""
    from physmodpo_core.spec import load_spec, resolve_spec

    data = resolve_spec(load_spec(file)).to_dict()
    typer.echo(json.dumps(data, indent=2) if as_json else yaml.safe_dump(data, sort_keys=False).rstrip())
