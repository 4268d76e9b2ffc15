"""Files are written whole or not at all, with ordinary permissions."""

from __future__ import annotations

import os

import pytest

from eltrack.atomic import atomic_path


def test_written_file_has_the_users_default_permissions(tmp_path):
    target = tmp_path / "out.txt"
    with atomic_path(target) as tmp:
        tmp.write_text("hello")
    umask = os.umask(0)
    os.umask(umask)
    assert target.read_text() == "hello"
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask


def test_failed_write_leaves_the_previous_file_and_no_temporary(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("interrupted")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


FULL_DISK = """
import resource, signal, sys
import numpy as np, xarray as xr
from eltrack import save_dataset

# A file-size limit stands in for a full disk: a write past it fails (EFBIG) as one past a
# disk's end does (ENOSPC), without a real disk to fill.
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, resource.RLIM_INFINITY))
ds = xr.Dataset({"a": ("t", np.random.default_rng(0).random(400_000))})
try:
    save_dataset(ds, sys.argv[1])
except OSError as exc:
    print("raised", exc.errno)
"""


def test_a_results_file_that_does_not_fit_raises_once_and_leaves_nothing(tmp_path):
    # HDF5 writing into the file itself printed its failures from finalizers ("Exception
    # ignored in h5py ... __dealloc__"), could leave its temporary file, and once crashed.
    import errno
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-c", FULL_DISK, str(tmp_path / "r.nc")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["raised", str(errno.EFBIG)]
    assert "Exception ignored" not in proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_result_saves_under_a_users_cluster_and_leaves_its_scheduler(tmp_path):
    # A dataset persisted on the user's cluster, saved while their client is the default:
    # written whole, and dask's scheduler is still theirs afterwards.
    import dask
    import distributed
    import numpy as np
    import xarray as xr

    from eltrack import load_dataset, save_dataset

    values = np.arange(100_000.0)
    with (
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0"
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        ds = xr.Dataset({"a": ("t", values)}).chunk({"t": 25_000}).persist()
        save_dataset(ds, tmp_path / "p.nc")
        assert dask.base.get_scheduler() == client.get
    np.testing.assert_array_equal(load_dataset(tmp_path / "p.nc")["a"].values, values)


def test_a_result_too_large_for_memory_is_written_straight_into_its_file(tmp_path, monkeypatch):
    import numpy as np
    import xarray as xr

    from eltrack import load_dataset, result, save_dataset

    ds = xr.Dataset({"a": ("t", np.linspace(0.0, 1.0, 1000))}, attrs={"scenario": "x = 1"})
    save_dataset(ds, tmp_path / "memory.nc")
    monkeypatch.setattr(result, "IN_MEMORY_BYTES", 0)

    def no_copy_in_memory(*args):
        raise AssertionError("encoded in memory above IN_MEMORY_BYTES")

    monkeypatch.setattr(result, "_encoded", no_copy_in_memory)
    save_dataset(ds, tmp_path / "direct.nc")
    for name in ("memory.nc", "direct.nc"):
        assert load_dataset(tmp_path / name).identical(ds)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["direct.nc", "memory.nc"]
