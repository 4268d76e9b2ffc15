"""The result of a run: an ``xarray.Dataset`` with named dimensions, units and provenance.

Variables (``coord`` = generalized coordinates, ``actuator`` = applied force components):
``p``, ``v`` (generalized position and velocity), the plant's native state groups (``eta``,
``nu`` for the ship), ``p_d``, ``p_d_dot``, ``p_d_ddot``, ``tau`` (generalized force of the law),
``tau_actuator`` (the force the actuators apply: body frame for a ship), ``z1``, ``z2``, the
controller's state blocks (``C1_hat``, ``C2_hat``, ``W_hat``, ``lambda_tau``, ``lambda_d`` for
the paper's law), ``loop_gain`` and ``adapting``.

Attributes: ``status`` (``"ok"`` or why the run stopped), ``stop_time``, ``fault_value``,
``n_steps``, ``dt``, ``horizon``, ``sim_wall_s``, ``compile_s``, ``late_start``, the metric
accumulators of the kernel, and, when built from a scenario, the scenario as TOML text.
"""

from __future__ import annotations

import io
import re
from pathlib import Path
from typing import Any

import xarray as xr

from .atomic import atomic_path
from .controllers.base import MONITORS, Controller
from .plants.base import Plant
from .reality import DIGITAL
from .references import Reference
from .sim.record import AuxLayout, RawRun, step_location
from .status import INTERRUPTED, MODEL_RAISED, OK, STATUS_MESSAGES, STOPS_IN_THE_LOOP

__all__ = [
    "component_units",
    "make_dataset",
    "save_dataset",
    "load_dataset",
    "short_status",
    "status_text",
    "step_location",
]


def status_text(
    code: int,
    stop_time: float,
    fault_value: float,
    error: str = "",
    k_done: int | None = None,
    dt: float | None = None,
) -> str:
    """Human-readable status: ``"ok"`` or what stopped the run, when, and the offending value
    (or, for a model that raised, its exception).

    With ``k_done`` (the valid samples) and ``dt``, a stop in the compiled loop also names
    where it arose: at the initial state, or in the RK4 step after the last valid sample
    (one of its stages, or its end).
    """
    if code == OK:
        return "ok"
    what = STATUS_MESSAGES.get(code, f"status {code}")
    # Ten digits: the time of a step of a long run (1239.999 s, not 1240 s), without the
    # binary noise of k * dt.
    when = f"stopped at t = {stop_time:.10g} s"
    if code == INTERRUPTED:
        return f"{when}: {what}"
    if error:
        # A model's raise says where in the run it came: "a model raised in the RK4 step to
        # t = ..." (a Python model) or "... between t = ..." (a compiled one's, which unwinds
        # a stretch of steps).
        sep = " " if code == MODEL_RAISED else ": "
        return f"{when}: {what}{sep}{error}"
    text = f"{when}: {what} (value {fault_value:.6g})"
    if k_done is None or dt is None or code not in STOPS_IN_THE_LOOP:
        return text
    if k_done == 1:
        # Facts, not a guess: a step too large for the plant shows here, and so does a law
        # whose first forces and rates drive it out of its set within a step (the offset start
        # at any dt); the step's size is in the text for the reader to weigh.
        return f"{text} {step_location(k_done, dt)}; the initial state passes"
    return f"{text} {step_location(k_done, dt)}"


def short_status(status: str) -> str:
    """:func:`status_text` for a terminal's table: when and why, without the offending value
    and the where (``stopped at t = 0 s: loop gain |f| >= 1``); the files keep the whole."""
    return re.split(
        r" \(value | between t = | in the RK4 step | in the first RK4 step | at the initial state"
        r"| returned | is not positive definite ",
        status,
        maxsplit=1,
    )[0]


def _unit_attrs(attrs: dict[str, Any]) -> dict[str, Any]:
    # `units` is one string, as CF and xarray's plot labels read it: the unit when every
    # component shares it, else the components' units joined ("m, m, rad"); the list itself
    # is `component_units`, one per entry of the variable's last dimension.
    units = attrs.get("units")
    if not isinstance(units, (tuple, list)):
        return attrs
    listed = [str(u) for u in units]
    joined = listed[0] if len(set(listed)) == 1 else ", ".join(listed)
    return {**attrs, "units": joined, "component_units": listed}


def component_units(var: xr.DataArray, n: int) -> list[str]:
    """The unit of each of the ``n`` components of ``var`` (its last dimension).

    Reads ``component_units``; a file without it (one unit for all, or an earlier eltrack's
    list under ``units``) gives that unit ``n`` times or the list. Missing: empty strings.
    """
    listed = var.attrs.get("component_units")
    if listed is None:
        units = var.attrs.get("units", "")
        listed = [units] * n if isinstance(units, str) else units
    # A list attribute reads back from the file as a numpy array, one entry as a string.
    listed = [str(listed)] if isinstance(listed, str) else [str(u) for u in listed]
    return listed if len(listed) == n else [""] * n


def make_dataset(
    raw: RawRun,
    plant: Plant,
    reference: Reference,
    controller: Controller,
    layout: AuxLayout | None = None,
) -> xr.Dataset:
    """Assemble the Dataset of one run from its raw samples.

    Parameters
    ----------
    raw : RawRun
        What the simulator handed back (:func:`eltrack.sim.simulate.run`, or
        :meth:`eltrack.sim.batch_kernel.BatchRun.raw`).
    plant, reference, controller
        The run's components, which name and unit the variables.
    layout : AuxLayout, optional
        The layout of ``raw.aux``; by default the plant's (its ``n`` and actuator size), the
        layout every closed loop records.
    """
    n = plant.n
    if layout is None:
        layout = AuxLayout(n, plant.actuator_size)
    time = raw.time
    y = raw.y
    aux = raw.aux
    nx = plant.state_size
    p = aux[:, layout.p]
    v = aux[:, layout.v]
    coord_units = plant.coordinate_units
    vel_units = tuple(f"{u}/s" for u in coord_units)
    data: dict[str, tuple] = {
        "p": (("time", "coord"), p, {"long_name": "generalized position", "units": coord_units}),
        "v": (("time", "coord"), v, {"long_name": "generalized velocity", "units": vel_units}),
    }
    offset = 0
    for group in plant.state_groups:
        size = len(group.components)
        dim = "coord" if group.components == plant.coordinates else f"{group.name}_component"
        data[group.name] = (
            ("time", dim),
            y[:, offset : offset + size],
            {"long_name": group.long_name or group.name, "units": group.units},
        )
        offset += size
    ref = aux[:, layout.ref].reshape(len(time), 3, n)
    acc_units = tuple(f"{u}/s^2" for u in coord_units)
    data["p_d"] = (("time", "coord"), ref[:, 0], {"long_name": "reference", "units": coord_units})
    data["p_d_dot"] = (
        ("time", "coord"),
        ref[:, 1],
        {"long_name": "reference rate", "units": vel_units},
    )
    data["p_d_ddot"] = (
        ("time", "coord"),
        ref[:, 2],
        {"long_name": "reference acceleration", "units": acc_units},
    )
    data["tau"] = (
        ("time", "coord"),
        aux[:, layout.tau],
        {
            "long_name": "generalized force of the law (eq. 16)",
            # The force conjugate to each coordinate: N along a length, N m about an angle;
            # left blank for a coordinate of another unit.
            "units": tuple({"m": "N", "rad": "N m"}.get(u, "") for u in coord_units),
        },
    )
    data["tau_actuator"] = (
        ("time", "actuator"),
        aux[:, layout.u],
        {"long_name": "applied actuator force", "units": plant.actuator_units},
    )
    data["z1"] = (
        ("time", "coord"),
        aux[:, layout.z1],
        {"long_name": "tracking error (eq. 8)", "units": coord_units},
    )
    data["z2"] = (
        ("time", "coord"),
        aux[:, layout.z2],
        {
            "long_name": "the controller's velocity error (eq. 14 for the paper's law)",
            "units": vel_units,
        },
    )
    mons = aux[:, layout.monitors]
    data["loop_gain"] = (
        ("time",),
        mons[:, MONITORS.index("loop_gain")],
        {"long_name": "|f|", "units": "1"},
    )
    data["adapting"] = (
        ("time",),
        mons[:, MONITORS.index("adapting")],
        {"long_name": "1 where the adaptive laws are active (|z2| > sigma)"},
    )
    data["robust_gain"] = (
        ("time",),
        mons[:, MONITORS.index("robust_gain")],
        {"long_name": "bracket of Psi (eq. 16): lambda_tau |tau| + W^T h(Z) + lambda_d"},
    )
    if DIGITAL in controller.metadata:
        data["saturated"] = (
            ("time",),
            mons[:, MONITORS.index("saturated")],
            {"long_name": "1 where the command is beyond an actuator's limit", "units": "1"},
        )
    for name, block in controller.unpack_state(y[:, nx:]).items():
        spec = next(b for b in controller.state_blocks if b.name == name)
        attrs = {"long_name": spec.long_name}
        if spec.units is not None:
            attrs["units"] = spec.units
        elif spec.dims == ("actuator",):
            attrs["units"] = plant.actuator_units
        data[name] = (("time", *spec.dims), block, attrs)
    for key, (dims, arr, attrs) in list(data.items()):
        data[key] = (dims, arr, _unit_attrs(attrs))
    coords = {
        "time": ("time", time, {"units": "s"}),
        "coord": ("coord", list(plant.coordinates)),
        "actuator": ("actuator", list(plant.actuators)),
    }
    for group in plant.state_groups:
        if group.components != plant.coordinates:
            coords[f"{group.name}_component"] = (
                f"{group.name}_component",
                list(group.components),
            )
    stop_time = (raw.k_done - 1) * raw.dt if raw.status != OK else raw.n_steps * raw.dt
    attrs = {
        "status": status_text(
            raw.status, max(stop_time, 0.0), raw.fault_value, raw.error, raw.k_done, raw.dt
        ),
        "status_code": raw.status,
        "stop_time": float(max(stop_time, 0.0)),
        "fault_value": float(raw.fault_value),
        "n_steps": int(max(raw.k_done - 1, 0)),
        "n_steps_planned": int(raw.n_steps),
        "dt": raw.dt,
        "horizon": raw.n_steps * raw.dt,
        "record_every": raw.record_every,
        "sim_wall_s": raw.sim_wall_s,
        "compile_s": raw.compile_s,
        "late_start": raw.late_start,
        "late_start_requested": raw.late_start_requested,
        "accumulators": raw.acc,
        "n_actuators": plant.actuator_size,
        "plant": plant.name,
        "reference": reference.name,
        "controller": controller.name,
    }
    return xr.Dataset(data_vars=data, coords=coords, attrs=attrs)


# Results up to this size (of their arrays) are encoded in memory before they are written
# (save_dataset); larger ones straight into the file, as the memory would hold a whole copy.
IN_MEMORY_BYTES = 1 << 30


def save_dataset(ds: xr.Dataset, path: str | Path) -> Path:
    """Write a result to NetCDF (HDF5, compressed), whole or not at all.

    The file is written under a temporary name in the same folder and renamed into place, so
    an interrupted write never leaves a truncated file behind. A result of up to
    :data:`IN_MEMORY_BYTES` is encoded in memory first and written as bytes, so that a full
    disk raises one ``OSError``.
    """
    path = Path(path)
    # Byte shuffle, then the lightest deflate: on the paper run's full series, 0.7 s and 18 MB
    # against 1.6 s and 22 MB for deflate level 4 alone (shuffling groups the float64s'
    # slowly varying high bytes, which is what compresses).
    encoding = {
        name: {"zlib": True, "complevel": 1, "shuffle": True}
        for name in ds.data_vars
        if ds[name].dtype.kind == "f" and ds[name].ndim > 0
    }
    with atomic_path(path) as tmp:
        if ds.nbytes <= IN_MEMORY_BYTES:
            # HDF5 writing into the file itself met a full disk with errors it printed from
            # finalizers, a file left behind and once a crash; a plain write raises one
            # OSError. As fast (0.57 s against 0.89 s for the paper run, the same bytes).
            data = _encoded(ds.compute(), encoding)
            with tmp.open("wb") as fh:
                fh.write(data)
        else:
            ds.to_netcdf(tmp, engine="h5netcdf", encoding=encoding)
    return path


def _encoded(ds: xr.Dataset, encoding: dict[str, Any]) -> memoryview:
    """``ds`` as the bytes of its NetCDF4 file (computed arrays only)."""
    from xarray.backends import H5NetCDFStore
    from xarray.backends.locks import HDF5_LOCK

    # The store opened with xarray's own HDF5 lock: ds.to_netcdf() would take its lock from
    # dask's scheduler, and under a distributed client (a campaign's, a user's) that is a
    # lock on the cluster named after the target, which an in-memory one cannot be.
    buffer = io.BytesIO()
    store = H5NetCDFStore.open(buffer, mode="w", lock=HDF5_LOCK)
    try:
        ds.dump_to_store(store, encoding=encoding)
    finally:
        store.close()
    return buffer.getbuffer()


def load_dataset(path: str | Path) -> xr.Dataset:
    """Read a result written by :func:`save_dataset` into memory."""
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        return ds.load()
