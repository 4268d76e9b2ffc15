"""A campaign's folder: its manifest, its chunk files, its lock; the runs it holds, combined.

The client writes each finished chunk to ``DIR/chunks/`` as it arrives, whole or not at all,
so an interrupted campaign loses at most the chunks in flight; the same command resumes it,
after :func:`check_folder` has checked that ``DIR`` holds the same campaign (the manifest's
fingerprint). While a command runs on the folder it holds the folder's lock, and a second
command on it stops at once.
"""

from __future__ import annotations

import itertools
import json
import os
import re
import socket
import tomllib
import zipfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from ..atomic import atomic_path, check_writable
from ..metrics import with_per_unit
from .spec import Campaign, CampaignError, campaign_from_manifest, flatten

try:
    import fcntl
except ImportError:  # pragma: no cover - not on POSIX: no lock
    fcntl = None

__all__ = [
    "LOCK_FILE",
    "as_read",
    "check_folder",
    "chunk_path",
    "combine",
    "finished_chunks",
    "folder_lock",
    "load_chunk",
    "open_campaign",
    "remove_unused",
    "with_parameters",
    "write_manifest",
]

LOCK_FILE = ".lock"
"""The lock's file in a campaign folder: there only while a command runs on the folder."""

# Seven digits or more: zero-padded to seven, as chunk_path writes them.
_CHUNK_FILE = re.compile(r"^runs-(\d{7,})-(\d{7,})\.npz$")


def chunk_path(folder: Path, first: int, last: int) -> Path:
    """The file of the chunk of runs ``first`` to ``last`` (both included)."""
    return folder / "chunks" / f"runs-{first:07d}-{last:07d}.npz"


def finished_chunks(folder: Path) -> list[tuple[int, int, Path]]:
    """The chunk files in ``folder`` as ``(first run, last run, path)``, by first run.

    Raises :class:`CampaignError` when two files hold the same run.
    """
    chunks = folder / "chunks"
    if not chunks.is_dir():
        return []
    out = []
    for entry in sorted(chunks.iterdir()):
        match = _CHUNK_FILE.match(entry.name)
        if match:
            out.append((int(match.group(1)), int(match.group(2)), entry))
    # Sorted by first run (the names are zero-padded): an overlap is with the chunk before.
    for (_, last, before), (first, _, after) in itertools.pairwise(out):
        if first <= last:
            raise CampaignError(
                f"{after} and {before} hold the same runs (from {first}): two commands wrote to "
                f"{folder} at once? Delete one of the two files to go on"
            )
    return out


def remove_unused(folder: Path, made: bool) -> None:
    """Remove ``folder`` if this command ``made`` it and left it empty (it never started)."""
    if made and folder.is_dir() and not any(folder.iterdir()):
        folder.rmdir()


@contextmanager
def folder_lock(folder: Path) -> Iterator[None]:
    """Hold ``folder`` for this command alone: a second command on it stops at once, instead
    of simulating the same runs into chunk files of its own.

    The lock is ``flock`` on the file :data:`LOCK_FILE`, which holds who has it and is removed
    when the block ends (finished, failed or interrupted). The file is removed while it is
    still locked, and a command that gets the lock checks that the file it locked is still
    the one at that name: one that opened the file just before its holder removed it would
    otherwise hold a lock on a removed file, beside a third command holding the new one.
    """
    if fcntl is None:  # pragma: no cover - not on POSIX: no lock
        yield
        return
    path = folder / LOCK_FILE
    while True:
        handle = open(path, "a+")  # noqa: SIM115 - closed below, on every path
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "another process"
            handle.close()
            raise CampaignError(
                f"{folder}: another campaign command ({holder}) is running on this folder"
            ) from None
        except BaseException:
            handle.close()
            raise
        try:
            here = os.stat(path)
            mine = os.fstat(handle.fileno())
            current = (here.st_dev, here.st_ino) == (mine.st_dev, mine.st_ino)
        except FileNotFoundError:
            current = False
        if current:
            break
        handle.close()  # a removed file's lock: try the file now at that name
    try:
        handle.seek(0)
        handle.truncate()
        handle.write(f"pid {os.getpid()} on {socket.gethostname()}")
        handle.flush()
        yield
    finally:
        # Removed before the lock is let go (closing the file lets it go), see above.
        try:
            path.unlink(missing_ok=True)
        finally:
            handle.close()


def check_folder(folder: str | Path, campaign: Campaign) -> bool:
    """Check that ``folder`` can hold ``campaign``; True when it already does (a resume).

    Raises
    ------
    CampaignError
        The folder holds another campaign (the message names what differs), or it exists,
        is not empty and holds no campaign, or it cannot be written (or created).
    """
    folder = Path(folder)
    try:
        # Nothing is made here: the folder is, only once the campaign starts.
        check_writable(folder)
    except OSError as exc:
        raise CampaignError(
            f"{folder}: cannot write there ({exc.strerror or exc}); choose another --out"
        ) from None
    manifest = folder / "campaign.json"
    mine = campaign.fingerprint()
    if manifest.is_file():
        try:
            stored = json.loads(manifest.read_text())["fingerprint"]
            if not isinstance(stored, dict):
                raise TypeError
        except (ValueError, KeyError, TypeError):
            raise CampaignError(f"{manifest}: unreadable; not a campaign folder?") from None
        for key in mine:
            if stored.get(key) != mine[key]:
                what = _difference(key, stored.get(key), mine[key])
                raise CampaignError(
                    f"{folder} holds another campaign ({what}); resume it with its own "
                    "spec and --set values, or choose another --out"
                )
        return True
    # A lone lock file is a running command's that has not written its manifest yet, or a
    # killed command's.
    if folder.exists() and (
        not folder.is_dir() or any(p.name != LOCK_FILE for p in folder.iterdir())
    ):
        raise CampaignError(f"{folder}: exists and is not a campaign folder; choose another --out")
    return False


def _difference(key: str, there: Any, here: Any) -> str:
    """What differs between a folder's fingerprint entry and this campaign's, for a message:
    the dotted keys of a scenario or of the plant's files."""
    if key == "scenario" and isinstance(there, str):
        old, new = flatten(tomllib.loads(there)), flatten(tomllib.loads(here))
    elif key == "files" and isinstance(there, dict):
        old, new = there, here
    elif key == "vary" and isinstance(there, list) and isinstance(here, list):
        for i, (a, b) in enumerate(zip(there, here, strict=False)):
            if a != b and isinstance(a, dict) and isinstance(b, dict):
                fields = sorted(k for k in {*a, *b} if a.get(k) != b.get(k))
                return f"vary[{i}] differs in {', '.join(fields)}: {a} there, {b} here"
        return f"vary differs: {len(there)} parameters there, {len(here)} here"
    else:
        return f"{key} differs"
    keys = [k for k in sorted({*old, *new}) if old.get(k) != new.get(k)]
    if key == "files":
        return f"the file that {', '.join(keys)} names has changed"
    shown = [f"{k} = {old.get(k)!r} there, {new.get(k)!r} here" for k in keys[:3]]
    more = f" and {len(keys) - 3} more" if len(keys) > 3 else ""
    return "scenario differs: " + "; ".join(shown) + more


def write_manifest(folder: Path, campaign: Campaign, extra: dict[str, Any]) -> None:
    """Write ``campaign.json``: the spec, its fingerprint and ``extra`` (the last session)."""
    manifest = folder / "campaign.json"
    data = {
        "name": campaign.spec.name,
        "description": campaign.spec.description,
        "runs": campaign.runs,
        "spec": campaign.text,
        "fingerprint": campaign.fingerprint(),
        **extra,
    }
    with atomic_path(manifest) as tmp:
        tmp.write_text(json.dumps(data, indent=2) + "\n")


def _parameter_variables(campaign: Campaign, index: Sequence[int]) -> dict[str, Any]:
    values = [campaign.parameters(i) for i in index]
    out: dict[str, Any] = {}
    for p in campaign.spec.vary:
        column = [v[p.key] for v in values]
        if all(isinstance(x, bool) for x in column):
            arr = np.array(column, dtype=bool)
        elif all(isinstance(x, int) and not isinstance(x, bool) for x in column):
            arr = np.array(column, dtype=np.int64)
        elif all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in column):
            arr = np.array(column, dtype=np.float64)
        else:
            arr = np.array(
                [x if isinstance(x, str) else json.dumps(x) for x in column], dtype=object
            )
        out[p.key] = ("run", arr, {"distribution": p.distribution})
    return out


def with_parameters(ds: xr.Dataset, campaign: Campaign) -> xr.Dataset:
    """A chunk's Dataset with each run's varied values, one variable per dotted key."""
    params = _parameter_variables(campaign, ds["run"].values.tolist())
    return ds.assign(params)


# A chunk file is a plain numpy archive (no pickled objects) of the chunk Dataset's arrays,
# with its dimensions and attributes as JSON: about a millisecond to write or read, where a
# NetCDF file of the same few dozen small variables costs tens of milliseconds each way, time
# the client would take from the workers' cores on a small machine.


def _chunk_record(ds: xr.Dataset) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """A chunk Dataset as a chunk file holds it: plain arrays, and a JSON-ready layout."""
    arrays: dict[str, np.ndarray] = {}
    layout: dict[str, Any] = {"attrs": dict(ds.attrs), "coords": {}, "data_vars": {}}
    for kind, variables in (("coords", ds.coords), ("data_vars", ds.data_vars)):
        for name, var in variables.items():
            values = var.values
            if values.dtype == object:
                values = values.astype(str)
            key = f"a{len(arrays)}"
            arrays[key] = values
            layout[kind][name] = {"key": key, "dims": list(var.dims), "attrs": dict(var.attrs)}
    return arrays, layout


def _chunk_dataset(arrays: Any, layout: dict[str, Any]) -> xr.Dataset:
    """The chunk Dataset of a chunk file's arrays (a mapping by key) and parsed layout."""
    parts = {
        kind: {
            name: (meta["dims"], arrays[meta["key"]], meta["attrs"])
            for name, meta in layout[kind].items()
        }
        for kind in ("coords", "data_vars")
    }
    return xr.Dataset(parts["data_vars"], coords=parts["coords"], attrs=layout["attrs"])


def as_read(ds: xr.Dataset, path: Path | None = None) -> xr.Dataset:
    """What :func:`load_chunk` of ``ds``'s chunk file gives; with ``path``, that file is
    written too (whole or not at all)."""
    arrays, layout = _chunk_record(ds)
    text = json.dumps(layout)
    if path is not None:
        with atomic_path(path) as tmp, tmp.open("wb") as fh:
            np.savez(fh, **arrays, layout=np.array(text))
    return _chunk_dataset(arrays, json.loads(text))


def load_chunk(path: Path) -> xr.Dataset:
    """A chunk file's Dataset; :class:`CampaignError` naming the file if it is damaged."""
    try:
        with np.load(path, allow_pickle=False) as archive:
            return _chunk_dataset(archive, json.loads(str(archive["layout"])))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        # Written whole or not at all, so damaged afterwards (a disk, a copy, a hand).
        raise CampaignError(
            f"{path}: unreadable chunk file ({type(exc).__name__}: {exc}); delete it and run "
            "the command again to redo its runs"
        ) from None


def combine(parts: list[xr.Dataset], campaign: Campaign) -> xr.Dataset:
    """Chunks (as read from their files) as one campaign Dataset, its runs in order."""
    if not parts:
        return _finalize(xr.Dataset(coords={"run": ("run", np.zeros(0, np.int64))}), campaign)
    ds = xr.concat(parts, dim="run", data_vars="all", join="outer", combine_attrs="drop")
    ds = ds.sel(run=ds["run"] < campaign.runs)
    return _finalize(ds, campaign)


def _metric_names(ds: xr.Dataset) -> list[str]:
    return list(with_per_unit([str(n) for n in ds.data_vars if str(n).startswith("rms_z1_")]))


def _finalize(ds: xr.Dataset, campaign: Campaign) -> xr.Dataset:
    ds = ds.sortby("run")
    for name in ds.data_vars:
        # Text comes from a chunk file as fixed-width strings, from a worker as objects.
        if ds[name].dtype == object:
            ds[name] = ds[name].astype(str)
    ds.attrs = {
        "campaign": campaign.spec.name,
        "description": campaign.spec.description,
        "seed": campaign.spec.seed,
        "runs_planned": campaign.runs,
        "runs_done": int(ds.sizes.get("run", 0)),
        "parameters": list(campaign.keys),
        # With the per-unit RMS of z1 that the chunks hold (in the order the chunks made them,
        # the plant's units' order); a folder of an eltrack that did not store them lacks
        # their arrays, which the tables then leave out. Read from the data, not by building
        # the plant again (a URDF or a user's module would be loaded for a list of names).
        "metrics": _metric_names(ds),
        "scenario": campaign.scenario.to_toml(),
        "spec": campaign.text,
    }
    return ds


def open_campaign(folder: str | Path, campaign: Campaign | None = None) -> xr.Dataset:
    """The finished runs of a campaign folder as one Dataset with a ``run`` dimension.

    Parameters
    ----------
    folder : str or Path
        A campaign's ``--out`` folder.
    campaign : Campaign, optional
        Keep only its runs (``run < campaign.runs``) and take its attributes; default: the
        spec stored in the folder.

    Returns
    -------
    xarray.Dataset
        Per run: the varied parameters (by dotted key), ``status``, ``status_code``,
        ``stop_time``, ``n_steps``, the notes §7 metrics, and the series when the campaign kept
        them.
    """
    folder = Path(folder)
    if campaign is None:
        manifest = folder / "campaign.json"
        if not manifest.is_file():
            raise CampaignError(f"{folder}: not a campaign folder (no campaign.json)")
        stored = json.loads(manifest.read_text())
        campaign = campaign_from_manifest(stored, folder)
    parts = [load_chunk(p) for first, _, p in finished_chunks(folder) if first < campaign.runs]
    return combine(parts, campaign)
