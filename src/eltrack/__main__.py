"""The ``eltrack`` command's entry point (also ``python -m eltrack``).

For ``eltrack campaign`` on the embedded cluster, the workers' fork server is started before
anything else is imported: the server's imports are what the cluster's start waits for, and
the command line's own (typer, rich: 0.1 s) then run beside them (docs/design.md). Every
other command goes straight to :mod:`eltrack.cli`.
"""

from __future__ import annotations

import sys


def _local_campaign(args: list[str]) -> bool:
    """Whether the arguments ask for a campaign on the embedded cluster (not for its help)."""
    if args[:1] != ["campaign"]:
        return False
    return not any(a in ("--help", "-h") or a.split("=", 1)[0] == "--scheduler" for a in args)


def main() -> None:
    """Run the ``eltrack`` command line."""
    if _local_campaign(sys.argv[1:]):
        from .forkserver import start_forkserver

        start_forkserver()
    from .cli import main as cli_main

    cli_main()


if __name__ == "__main__":
    main()
