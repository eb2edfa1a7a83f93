"""`physmodpo plugins ...`: list registered plugins and run their contract checks."""

from __future__ import annotations

import json
from typing import Annotated, Optional

import typer

from .common import CLIError, domain_errors

app = typer.Typer(help="List plugins and run their contract checks.", no_args_is_help=True)


@app.command("list")
@domain_errors
def list_plugins(
    kind: Annotated[Optional[str], typer.Option("--kind", "-k", help="Only this kind.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
) -> None:
    """List every registered plugin by kind."""
    from physmodpo_core.params import describe_params
    from physmodpo_core.registry import get_registry

    infos = get_registry().all(kind)
    if as_json:
        out: dict = {k: [] for k in ([kind] if kind else get_registry().kinds())}
        for i in infos:
            out[i.kind].append({"name": i.name, "summary": i.summary, "distribution": i.distribution,
                                "version": i.version, "params": describe_params(i.params)})
        typer.echo(json.dumps(out, indent=2))
        return
    if not infos:
        typer.echo("no plugins registered" + (f" of kind {kind}" if kind else ""))
        return
    width = max(len(i.name) for i in infos)
    current = None
    for i in infos:
        if i.kind != current:
            current = i.kind
            typer.echo(f"{current}s:")
        typer.echo(f"  {i.name:<{width}}  {i.summary}  [{i.distribution} {i.version}]")


@app.command("check")
@domain_errors
def check_plugin(
    name: Annotated[str, typer.Argument(help="Plugin name.")],
    kind: Annotated[Optional[str], typer.Option("--kind", "-k", help="Kind, when the name is used by several.")] = None,
) -> None:
    """Run a plugin's contract checks; exit 1 if any fails."""
    from physmodpo_core.registry import get_registry
    from physmodpo_core.testing import run_checks

    reg = get_registry()
    infos = [reg.get(kind, name)] if kind else reg.find(name)
    if not infos:
        from physmodpo_core.params import suggest

        every = [i.name for i in reg.all()]
        raise CLIError(f"unknown plugin {name!r}{suggest(name, every)}; see `physmodpo plugins list`")
    if len(infos) > 1:
        raise CLIError(f"{name!r} names plugins of several kinds ({', '.join(i.kind for i in infos)}); pass --kind")
    outcomes = run_checks(infos[0])
    for o in outcomes:
        mark = "PASS" if o.passed else "FAIL"
        typer.echo(f"{mark}  {o.id}  ({o.seconds:.2f} s){'  ' + o.message if o.message else ''}")
    failed = sum(not o.passed for o in outcomes)
    typer.echo(f"{len(outcomes) - failed} passed, {failed} failed")
    if failed:
        raise typer.Exit(1)


