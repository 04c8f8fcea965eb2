"""The 'halteres' command's typer applications: the top-level 'app' (with '--version') and its
groups 'simulate', 'import' and 'bench', with no commands of their own (the group modules add them)."""

from __future__ import annotations

from typing import Any

import typer
from typer.core import TyperGroup


class BenchGroup(TyperGroup):
    """'halteres bench': an unknown benchmark's error lists the benchmarks there are."""

    def resolve_command(self, ctx: Any, args: list[str]) -> Any:
        try:
            return super().resolve_command(ctx, args)
        except Exception as exc:  # the parser's UsageError (click's, or typer's vendored copy)
            if args and isinstance(getattr(exc, "message", None), str):
                names = ", ".join(self.list_commands(ctx))
                setattr(exc, "message", f"bench has no benchmark {args[0]!r}; it takes one of: {names} (none: speed)")  # noqa: B010
            raise


app = typer.Typer(
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    help="Gyro-based camera-motion compensation and EMD optical flow for unsteady robots.",
)
simulate_app = typer.Typer(no_args_is_help=True, help="Write a simulated recording.")
import_app = typer.Typer(
    no_args_is_help=True,
    help="Turn a log into a halteres HDF5 file: a recording, a flow-sensor log or a gyro-only log.",
)
bench_app = typer.Typer(
    cls=BenchGroup,
    help="Benchmarks: with no name, the speed tables (halteres bench speed).",
)


def _version(value: bool) -> None:
    if value:
        from .. import __version__
        from ..fastpath import core_info

        typer.echo(f"halteres {__version__}")
        typer.echo(f"core: {core_info()}")
        raise typer.Exit(0)


@app.callback()
def _top(
    version: bool = typer.Option(
        False,
        "--version",
        is_eager=True,
        callback=_version,
        help="Print the version and which core computes the flow (the C core or numpy), then exit.",
    ),
) -> None:
    """Gyro-based camera-motion compensation and EMD optical flow for unsteady robots."""


app.add_typer(simulate_app, name="simulate")
app.add_typer(import_app, name="import")
app.add_typer(bench_app, name="bench")
