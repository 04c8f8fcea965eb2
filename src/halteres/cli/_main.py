"""Running the command line: :func:`main` calls the typer ``app`` and turns a usage error into one
``error:`` line with exit code 2; :func:`run` is the console script's entry point."""

from __future__ import annotations

from ._app import app
from ._common import console, err_console


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code. A usage error is one ``error:`` line, code 2."""
    try:
        result = app(args=argv, prog_name="halteres", standalone_mode=False)
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else 1
    except Exception as exc:
        # The parser's errors (click's, or the copy vendored by recent typer) carry these two.
        message, code = getattr(exc, "format_message", None), getattr(exc, "exit_code", None)
        if not (callable(message) and isinstance(code, int)):
            raise
        text = str(message())
        if type(exc).__name__ == "NoArgsIsHelpError":  # bare `halteres`: the help, not an error
            console.print(text, markup=False, highlight=False)
            return 0
        err_console.print(f"error: {' '.join(text.split())}", markup=False, highlight=False, soft_wrap=True)
        return code
    return result if isinstance(result, int) else 0


def run(argv: list[str] | None = None) -> int:
    """Console-script entry point (``halteres = "halteres.cli:run"``): the exit code of :func:`main`."""
    return main(argv)
