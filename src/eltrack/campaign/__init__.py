"""Campaigns: many runs of one scenario with varied parameters, on Dask.

The modules, each importing only those before it:

- :mod:`~eltrack.campaign.distributions` and :mod:`~eltrack.campaign.spec`: the campaign spec
  (TOML) and the :class:`Campaign` it describes; run ``i``'s parameters;
- :mod:`~eltrack.campaign.plan`: chunks of consecutive runs, one task each;
- :mod:`~eltrack.campaign.task`: what a worker runs (a chunk, the worst run replayed);
- :mod:`~eltrack.campaign.store`: the folder (manifest, chunk files, lock) and the runs it holds;
- :mod:`~eltrack.campaign.session` and :mod:`~eltrack.campaign.waiting`: what a session did;
  waiting for futures with an ear for Ctrl-C;
- :mod:`~eltrack.campaign.report`: runs.csv, the summaries, the figures;
- :mod:`~eltrack.campaign.run`: :func:`run_campaign`, on a local cluster or a scheduler;
- :mod:`~eltrack.campaign.cli`: the ``eltrack campaign`` command's body;
- :mod:`~eltrack.campaign.forkserver` and :mod:`~eltrack.campaign.worker_image`: the local
  cluster's workers' start (a fork server, and the module every worker starts from).

The names below are imported on first use (PEP 562), as :mod:`eltrack`'s are: the command
starts the workers' fork server (:mod:`eltrack.campaign.forkserver`, standard library only)
before it imports numba, xarray and Dask, and importing that module imports this package
first.
"""

from __future__ import annotations

TYPE_CHECKING = False

# Public name -> its module in this package.
_EXPORTS: dict[str, str] = {
    "Campaign": "spec",
    "CampaignError": "spec",
    "CampaignRun": "session",
    "CampaignSpec": "spec",
    "INVALID": "spec",
    "LOCAL_CLUSTER_CONFIG": "run",
    "check_folder": "store",
    "load_campaign": "spec",
    "open_campaign": "store",
    "run_campaign": "run",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> object:
    import importlib

    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})


if TYPE_CHECKING:
    from .run import LOCAL_CLUSTER_CONFIG as LOCAL_CLUSTER_CONFIG
    from .run import run_campaign as run_campaign
    from .session import CampaignRun as CampaignRun
    from .spec import INVALID as INVALID
    from .spec import Campaign as Campaign
    from .spec import CampaignError as CampaignError
    from .spec import CampaignSpec as CampaignSpec
    from .spec import load_campaign as load_campaign
    from .store import check_folder as check_folder
    from .store import open_campaign as open_campaign
