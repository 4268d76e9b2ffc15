"""The ``eltrack`` command's entry point, also run by ``python -m eltrack``.

The command line's module imports typer and rich (0.1-0.2 s); a Ctrl-C during that import
would end in Python's traceback of the import machinery. Here, where nothing but this file
has been imported (``eltrack/__init__.py`` imports its names on first use), it ends the command
as a Ctrl-C anywhere else does: exit status 130, no traceback.
"""

from __future__ import annotations

import sys


def main() -> None:
    """Run the ``eltrack`` command (:func:`eltrack.cli.main`)."""
    try:
        from .cli import main as command
    except KeyboardInterrupt:
        sys.exit(130)  # the command's status for a Ctrl-C (cli.EXIT_INTERRUPTED)
    command()


if __name__ == "__main__":
    main()
