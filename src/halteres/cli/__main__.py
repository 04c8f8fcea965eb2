"""'python -m halteres.cli': the 'halteres' command."""

import sys

from . import run

sys.exit(run())
