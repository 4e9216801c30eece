"""The typer application of the ``cgi`` console script; command modules register on it."""

from __future__ import annotations

import typer

from cgi_infer import __version__

app = typer.Typer(
    name="cgi",
    help="Infer geometric constraints (hinges, drawers, collars, pen on paper, ...) "
    "from recorded human demonstrations.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # Inherited by every command: `cgi infer -h` is `cgi infer --help`.
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"cgi {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version_callback, is_eager=True, help="Print the version."
    ),
) -> None:
    """cgi: constraint inference from demonstrations."""
