"""The 'halteres' command (typer): a thin layer over the library's functions, one module per group.

Layout
------
'_app'
    The typer applications: 'app' (top level), 'simulate_app', 'import_app', 'bench_app'.
'_main'
    :func:`main` / :func:`run`: runs 'app' and turns every failure into one 'error:' line.
'simulate', 'info', 'processing' (flow, calibrate), 'stabilise' (derotate), 'imports', 'bench', 'demo'
    The commands, one module per group.
'_common', '_options', '_calibration', '_check', '_tables'
    What the command modules share: terminal output and the bad-input handler; option parsing and
    validation; the derotating commands' calibration, motion check, and calibration tables.

Adding a command
----------------
Create 'src/halteres/cli/<name>.py' with a docstring saying its one job, import the application
it joins and decorate the command, then add ONE import line for the module below (the import
registers the command)::

    from ._app import app            # or bench_app, simulate_app, import_app
    from ._common import handled

    @app.command()
    @handled                         # halteres.errors and OSError -> one 'error:' line, exit 2
    def report(...) -> None: ...

Keep the work in a library function; the command module parses options and prints. Check option
values with '_options' so that every command applies the same rules while the command line is
read, before any work: 'callback=positive' ('non_negative', 'finite', 'at_least(n)',
'in_range(a, b)') on numbers, 'out_option(help)' for '-o/--out' ('output_folder' for a
folder), 'fov_option' / 'bias_option' for the comma-separated lists ('--fov H,V'), and
'grouped_options' for options several commands share (as the arena options of 'simulate' and the
derotating commands' 'calibration_options' do).

Exit codes: 0 done; 2 a usage error or bad input (one 'error:' line); 1 a bug of ours (one
'error:' line naming the crash file with the traceback, see '_main').
"""

from __future__ import annotations

from . import avoid as _avoid_commands  # noqa: F401  (avoid, bench avoid: issue 12)
from . import bench, demo, imports, info, processing, simulate, stabilise  # noqa: F401  (each registers its commands)
from . import fixed as _fixed_commands  # noqa: F401  (fixed, bench embedded: issue 10)
from . import fuzz as _fuzz_commands  # noqa: F401  (bench fuzz: issue 13)
from . import report as _report_commands  # noqa: F401  (report, spectrum, batch, reproduce: issue 11)
from ._app import app
from ._main import main, run

__all__ = ["app", "main", "run"]
