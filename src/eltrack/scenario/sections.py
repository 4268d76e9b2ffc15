"""The plant and reference tables of a scenario: each ``kind`` selects its model (a tagged
union), and each model builds its component.

The controller tables are declared with their laws (:mod:`eltrack.controllers.registry`).
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal, get_args

from pydantic import Field, SerializerFunctionWrapHandler, field_validator, model_serializer

from ..controllers.registry import ConfigSection as _Section
from ..plants.arm2 import arm2_plant
from ..plants.base import Plant
from ..plants.current import OceanCurrent
from ..plants.el import el_plant
from ..plants.urdf import urdf_plant
from ..plants.user import call_factory, load_user_module, user_function
from ..plants.usv import usv_plant
from ..plants.usv_hand import HAND_OUTPUTS, usv_hand_plant
from ..plants.waves import Waves
from ..references import (
    Reference,
    circle_reference,
    csv_reference,
    figure_eight_reference,
    line_turn_reference,
    load_python_reference,
    sinusoid_reference,
)
from .errors import ScenarioError

__all__ = [
    "PLANT_KINDS",
    "REFERENCE_KINDS",
    "Arm2PlantConfig",
    "CircleReferenceConfig",
    "CsvReferenceConfig",
    "CurrentConfig",
    "Disturbance",
    "FigureEightReferenceConfig",
    "JointDisturbance",
    "LineTurnReferenceConfig",
    "PlantConfig",
    "PythonPlantConfig",
    "PythonReferenceConfig",
    "ReferenceConfig",
    "SinusoidReferenceConfig",
    "UrdfPlantConfig",
    "UsvPlantConfig",
    "UsvUnderactuatedPlantConfig",
    "WavesConfig",
]

# --- plants -------------------------------------------------------------------------------


class Disturbance(_Section):
    """``d_i(t) = offset_i + sin_amplitude_i sin(w_i t) + cos_amplitude_i cos(w_i t)``."""

    offset: list[float] = [0.0, 0.0, 0.1]
    sin_amplitude: list[float] = [0.5, 0.0, 0.0]
    cos_amplitude: list[float] = [0.0, -0.1, 0.0]
    frequency: list[float] = [1.0, 1.0, 1.0]


class CurrentConfig(_Section):
    """``[plant.current]``: an ocean current (plants/current.py; docs/equations.md E1-E4).

    ``speed`` (m/s) and ``direction`` (rad, the earth-frame direction it flows towards) are the
    means; ``time_constant`` (s) > 0 with ``speed_std`` (m/s) or ``direction_std`` (rad) makes
    them first-order Gauss-Markov processes drawn from ``seed`` on a grid of ``horizon`` s.
    """

    speed: float = Field(0.0, ge=0)
    direction: float = 0.0
    time_constant: float = Field(0.0, ge=0)
    speed_std: float = Field(0.0, ge=0)
    direction_std: float = Field(0.0, ge=0)
    seed: int = Field(0, ge=0)
    horizon: float = Field(1000.0, gt=0)

    def build(self) -> OceanCurrent:
        """The current this table describes."""
        return OceanCurrent(**self.model_dump())


class WavesConfig(_Section):
    """``[plant.waves]``: a long-crested JONSWAP sea state at model scale (plants/waves.py;
    docs/equations.md E5-E10).

    ``hs`` significant height (m), ``tp`` peak period (s), ``heading`` (rad, the earth-frame
    direction the waves travel towards), ``gamma`` the peak enhancement, ``components`` the
    number of harmonics, ``seed`` their phases and frequencies, ``drift`` the second-order
    slowly varying drift force on or off.
    """

    hs: float = Field(0.0, ge=0)
    tp: float = Field(1.0, gt=0)
    heading: float = 0.0
    gamma: float = Field(3.3, ge=1, le=7)
    components: int = Field(100, ge=1, le=10000)
    seed: int = Field(0, ge=0)
    drift: bool = True

    def build(self) -> Waves:
        """The sea state this table describes."""
        return Waves(**self.model_dump())


class _ShipTable(_Section):
    """What the tables of every plant built on the ship share (plants/usv.py, plants/usv_hand.py):
    its parameter set, the true plant's factors (notes §1), its start and its disturbance."""

    kind: str = ""
    PATH_KEYS = ("parameters",)
    parameters: str = "cybership2"
    mass_factor: float = Field(1.2, gt=0)
    coriolis_factor: float = Field(1.2, ge=0)
    damping_factor: float = Field(1.2, ge=0)
    initial_position: list[float] = [5.0, 0.0, math.pi / 2]
    initial_velocity: list[float] = [0.0, 0.0, 0.0]
    disturbance: Disturbance = Disturbance()

    @field_validator("initial_position", "initial_velocity")
    @classmethod
    def _three(cls, v: list[float]) -> list[float]:
        if len(v) != 3:
            raise ValueError("needs 3 entries (x, y, psi) or (u, v, r)")
        return v

    def ship_arguments(self) -> dict[str, Any]:
        """The keyword arguments these keys give the ship plant's builder."""
        d = self.disturbance
        for name in ("offset", "sin_amplitude", "cos_amplitude", "frequency"):
            if len(getattr(d, name)) != 3:
                raise ScenarioError(f"plant.disturbance.{name}: needs 3 entries")
        return {
            "parameters": self.parameters,
            "mass_factor": self.mass_factor,
            "coriolis_factor": self.coriolis_factor,
            "damping_factor": self.damping_factor,
            "disturbance_offset": tuple(d.offset),
            "disturbance_sin": tuple(d.sin_amplitude),
            "disturbance_cos": tuple(d.cos_amplitude),
            "disturbance_frequency": tuple(d.frequency),
            "initial_eta": tuple(self.initial_position),
            "initial_nu": tuple(self.initial_velocity),
        }


class UsvPlantConfig(_ShipTable):
    """CyberShip II with uncertainty factors (notes §1), a body-frame disturbance and,
    optionally, an ocean current and waves (absent tables: none, the paper's plant)."""

    kind: Literal["usv"] = "usv"
    current: CurrentConfig | None = None
    waves: WavesConfig | None = None

    @model_serializer(mode="wrap")
    def _without_absent(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        # An absent current or sea state is left out (TOML has no null): a dumped scenario
        # reloads to the same plant.
        data = handler(self)
        for key in ("current", "waves"):
            if key in data and data[key] is None:
                del data[key]
        return data

    def build(self) -> Plant:
        """The plant this section describes."""
        return usv_plant(
            **self.ship_arguments(),
            current=self.current.build() if self.current is not None else None,
            waves=self.waves.build() if self.waves is not None else None,
        )


class UsvUnderactuatedPlantConfig(_ShipTable):
    """CyberShip II with surge force and yaw moment only (plants/usv_hand.py; docs/
    underactuated.md): its hand position (``output = "hand"``, two coordinates) or, as the
    naive ablation, its pose with the law's sway force dropped (``output = "pose"``).
    With ``output = "hand"``, ``initial_position`` is the hand point's ``(x, y)`` and the
    heading."""

    kind: Literal["usv_underactuated"] = "usv_underactuated"
    output: Literal[HAND_OUTPUTS] = "hand"  # type: ignore[valid-type]
    hand_distance: float = 0.5
    max_drift_angle: float = Field(math.pi / 2, gt=0, le=math.pi)
    min_speed: float = Field(0.05, ge=0)
    max_yaw_rate: float = Field(1.0, gt=0)

    def build(self) -> Plant:
        """The plant this section describes."""
        try:
            return usv_hand_plant(
                **self.ship_arguments(),
                output=self.output,
                hand_distance=self.hand_distance,
                max_drift_angle=self.max_drift_angle,
                min_speed=self.min_speed,
                max_yaw_rate=self.max_yaw_rate,
            )
        except ValueError as exc:
            raise ScenarioError(f"plant.{exc}") from None


class JointDisturbance(_Section):
    """Per coordinate ``d_i(t) = offset_i + sin_amplitude_i sin(w_i t) + cos_amplitude_i
    cos(w_i t)`` with ``w_i = frequency_i``, entering as in eq. (1): ``D p'' + V v + G + d =
    tau``. An empty list means zero (frequency: 1 rad/s)."""

    offset: list[float] = []
    sin_amplitude: list[float] = []
    cos_amplitude: list[float] = []
    frequency: list[float] = []

    def arguments(self) -> dict[str, list[float]]:
        """Keyword arguments of the EL plant builders (plants/el.py, arm2.py, urdf.py)."""
        return {
            "disturbance_offset": self.offset,
            "disturbance_sin": self.sin_amplitude,
            "disturbance_cos": self.cos_amplitude,
            "disturbance_frequency": self.frequency,
        }

    def check(self, n: int) -> None:
        """Each non-empty list has one entry per coordinate."""
        for name in ("offset", "sin_amplitude", "cos_amplitude", "frequency"):
            size = len(getattr(self, name))
            if size not in (0, n):
                raise ScenarioError(
                    f"plant.disturbance.{name}: has {size} entries, the plant has {n} coordinates"
                )


class Arm2PlantConfig(_Section):
    """The two-link planar arm with gravity (plants/arm2.py, Slotine and Li 1991 parameters)."""

    kind: Literal["arm2"] = "arm2"
    PATH_KEYS = ("parameters",)
    parameters: str = "arm2"
    link_mass_factors: list[float] = [1.0, 1.0]
    viscous_friction: list[float] = [0.0, 0.0]
    initial_position: list[float] = [0.0, 0.0]
    initial_velocity: list[float] = [0.0, 0.0]
    disturbance: JointDisturbance = JointDisturbance()

    @field_validator("link_mass_factors", "viscous_friction", "initial_position",
                     "initial_velocity")  # fmt: skip
    @classmethod
    def _two(cls, v: list[float]) -> list[float]:
        if len(v) != 2:
            raise ValueError("needs 2 entries (one per joint)")
        return v

    def build(self) -> Plant:
        """The plant this section describes."""
        self.disturbance.check(2)
        d = self.disturbance
        return arm2_plant(
            parameters=self.parameters,
            link_mass_factors=tuple(self.link_mass_factors),
            viscous_friction=tuple(self.viscous_friction),
            disturbance_offset=tuple(d.offset or [0.0, 0.0]),
            disturbance_sin=tuple(d.sin_amplitude or [0.0, 0.0]),
            disturbance_cos=tuple(d.cos_amplitude or [0.0, 0.0]),
            disturbance_frequency=tuple(d.frequency or [1.0, 1.0]),
            initial_position=tuple(self.initial_position),
            initial_velocity=tuple(self.initial_velocity),
        )


class UrdfPlantConfig(_Section):
    """Any fixed-base URDF robot through Pinocchio (plants/urdf.py; ``eltrack[urdf]``).

    ``urdf``: ``"arm2"`` (shipped), ``"panda"`` or ``"ur5"`` (example-robot-data),
    ``"example-robot-data:<path>"``, or a ``.urdf`` file. Empty ``initial_position`` means
    Pinocchio's neutral configuration.
    """

    kind: Literal["urdf"] = "urdf"
    PATH_KEYS = ("urdf",)
    urdf: str = "arm2"
    locked_joints: list[str] = []
    locked_positions: list[float] = []
    gravity: list[float] = [0.0, 0.0, -9.81]
    mass_factor: float = Field(1.0, gt=0)
    coriolis_factor: float = 1.0
    gravity_factor: float = 1.0
    initial_position: list[float] = []
    initial_velocity: list[float] = []
    disturbance: JointDisturbance = JointDisturbance()

    def build(self) -> Plant:
        """The plant this section describes."""
        return urdf_plant(
            self.urdf,
            self.initial_position or None,
            self.initial_velocity or None,
            locked_joints=self.locked_joints,
            locked_positions=self.locked_positions or None,
            gravity=self.gravity,
            mass_factor=self.mass_factor,
            coriolis_factor=self.coriolis_factor,
            gravity_factor=self.gravity_factor,
            **self.disturbance.arguments(),
        )


class PythonPlantConfig(_Section):
    """A plant written in Python (plants/user.py).

    ``module``: a ``.py`` file or an importable module; a relative path in a scenario file is
    relative to that file's folder.
    Either ``factory`` names a function returning an eltrack Plant, called with ``options``;
    or ``inertia``, ``coriolis``, ``gravity`` (and ``disturbance_function``) name the
    functions of eq. (1), run with this section's initial state, factors and disturbance.
    ``execution``: ``"auto"`` (compiled when every function is ``numba.njit``),
    ``"compiled"``, or ``"interpreted"`` (called back from the compiled loop).
    """

    kind: Literal["python"] = "python"
    PATH_KEYS = ("module",)
    module: str
    factory: str = ""
    options: dict[str, Any] = {}
    inertia: str = "inertia"
    coriolis: str = "coriolis"
    gravity: str = "gravity"
    disturbance_function: str = ""
    execution: Literal["auto", "compiled", "interpreted"] = "auto"
    name: str = "python"
    mass_factor: float = Field(1.0, gt=0)
    coriolis_factor: float = 1.0
    gravity_factor: float = 1.0
    initial_position: list[float] = []
    initial_velocity: list[float] = []
    coordinates: list[str] = []
    coordinate_units: list[str] = []
    actuator_units: list[str] = []
    disturbance: JointDisturbance = JointDisturbance()

    def build(self) -> Plant:
        """The plant this section describes."""
        module = load_user_module(self.module)
        if self.factory:
            # Compared with the defaults, not with the keys given: a dumped and reloaded
            # scenario states every key.
            unused = [
                key
                for key, field in type(self).model_fields.items()
                if key not in ("kind", "module", "factory", "options")
                and getattr(self, key) != field.default
            ]
            if unused:
                raise ScenarioError(
                    f"plant.{sorted(unused)[0]}: not used with plant.factory "
                    "(pass the factory's settings in plant.options)"
                )
            return call_factory(module, self.factory, dict(self.options))
        if self.options:
            raise ScenarioError("plant.options: only used with plant.factory")
        if not self.initial_position:
            raise ScenarioError("plant.initial_position: needed (one entry per coordinate)")
        n = len(self.initial_position)
        self.disturbance.check(n)
        disturbance = (
            user_function(module, self.disturbance_function, "disturbance_function")
            if self.disturbance_function
            else None
        )
        return el_plant(
            user_function(module, self.inertia, "inertia"),
            user_function(module, self.coriolis, "coriolis"),
            user_function(module, self.gravity, "gravity"),
            self.initial_position,
            self.initial_velocity or None,
            disturbance=disturbance,
            mass_factor=self.mass_factor,
            coriolis_factor=self.coriolis_factor,
            gravity_factor=self.gravity_factor,
            name=self.name,
            coordinates=self.coordinates or None,
            coordinate_units=self.coordinate_units or None,
            actuator_units=self.actuator_units or None,
            compiled={"auto": None, "compiled": True, "interpreted": False}[self.execution],
            metadata={"module": self.module},
            **self.disturbance.arguments(),
        )


PlantConfig = Annotated[
    UsvPlantConfig
    | UsvUnderactuatedPlantConfig
    | Arm2PlantConfig
    | UrdfPlantConfig
    | PythonPlantConfig,
    Field(discriminator="kind"),
]


# --- references ---------------------------------------------------------------------------


def _planar_coordinates(plant: Plant, kind: str) -> int:
    """3 for a plant in ``(x, y, psi)``, 2 for one that follows a point's path (a vessel's hand
    position): a planar reference gives what the plant's coordinates are."""
    if plant.n not in (2, 3):
        raise ScenarioError(
            f"reference.kind: {kind!r} is a planar path, for a plant of 2 or 3 coordinates; "
            f"this plant has {plant.n}"
        )
    return plant.n


class CircleReferenceConfig(_Section):
    """The paper's circle with heading along the tangent."""

    kind: Literal["circle"] = "circle"
    radius: float = Field(5.0, gt=0)
    angular_rate: float = 0.2
    center: list[float] = [0.0, 0.0]
    heading_offset: float = math.pi / 2

    def build(self, plant: Plant, horizon: float = 100.0) -> Reference:
        """The reference this section describes, for ``plant`` and a run of ``horizon`` s."""
        if len(self.center) != 2:
            raise ScenarioError("reference.center: needs 2 entries")
        return circle_reference(
            self.radius,
            self.angular_rate,
            tuple(self.center),
            self.heading_offset,
            coordinates=_planar_coordinates(plant, "circle"),
        )


class FigureEightReferenceConfig(_Section):
    """Figure-eight ``[c_x + A sin wt, c_y + B sin 2wt]`` with heading along the tangent."""

    kind: Literal["figure_eight"] = "figure_eight"
    x_amplitude: float = Field(6.0, gt=0)
    y_amplitude: float = Field(3.0, gt=0)
    angular_rate: float = Field(0.1, gt=0)
    center: list[float] = [0.0, 0.0]

    def build(self, plant: Plant, horizon: float = 100.0) -> Reference:
        """The reference this section describes, for ``plant`` and a run of ``horizon`` s."""
        if len(self.center) != 2:
            raise ScenarioError("reference.center: needs 2 entries")
        return figure_eight_reference(
            self.x_amplitude,
            self.y_amplitude,
            self.angular_rate,
            tuple(self.center),
            coordinates=_planar_coordinates(plant, "figure_eight"),
        )


class LineTurnReferenceConfig(_Section):
    """A straight line of ``length`` m along ``course`` (rad) at ``speed`` (m/s) from
    ``start``, then a circle of ``radius`` m turning ``turn`` (references/line_turn.py)."""

    kind: Literal["line_turn"] = "line_turn"
    start: list[float] = [0.0, 0.0]
    course: float = 0.0
    speed: float = Field(0.5, gt=0)
    length: float = Field(10.0, gt=0)
    radius: float = Field(5.0, gt=0)
    turn: Literal["left", "right"] = "left"

    def build(self, plant: Plant, horizon: float = 100.0) -> Reference:
        """The reference this section describes, for ``plant`` and a run of ``horizon`` s."""
        if len(self.start) != 2:
            raise ScenarioError("reference.start: needs 2 entries")
        return line_turn_reference(
            tuple(self.start),
            self.course,
            self.speed,
            self.length,
            self.radius,
            self.turn,
            coordinates=_planar_coordinates(plant, "line_turn"),
        )


class SinusoidReferenceConfig(_Section):
    """Per coordinate ``p_d = offset + amplitude * sin(angular_frequency * t + phase)``."""

    kind: Literal["sinusoid"] = "sinusoid"
    offset: list[float]
    amplitude: list[float]
    angular_frequency: list[float]
    phase: list[float] = []

    def build(self, plant: Plant, horizon: float = 100.0) -> Reference:
        """The reference this section describes, for ``plant`` and a run of ``horizon`` s."""
        for name in ("offset", "amplitude", "angular_frequency", "phase"):
            size = len(getattr(self, name))
            if size != plant.n and not (name == "phase" and size == 0):
                raise ScenarioError(
                    f"reference.{name}: has {size} entries, the plant has {plant.n} coordinates"
                )
        return sinusoid_reference(
            self.offset, self.amplitude, self.angular_frequency, self.phase or None
        )


class PythonReferenceConfig(_Section):
    """A reference from a user's function ``f(t, **options) -> (p_d, p_d', p_d'')``
    (references/user.py): compiled when it is ``numba.njit``, else called back.

    ``module``: a ``.py`` file (relative to the scenario file's folder) or an importable
    module; ``function`` names the function in it; ``options`` are its keyword arguments, real
    numbers. The derivatives are checked against central differences over the run's horizon.
    """

    kind: Literal["python"] = "python"
    PATH_KEYS = ("module",)
    module: str
    function: str = "reference"
    options: dict[str, float] = {}

    def build(self, plant: Plant, horizon: float = 100.0) -> Reference:
        """The reference this section describes, for ``plant`` and a run of ``horizon`` s."""
        return load_python_reference(
            self.module, self.function, dict(self.options), horizon=horizon
        )


class CsvReferenceConfig(_Section):
    """A reference through the samples of a CSV file (references/table.py, spline.py).

    ``file``: relative to the scenario file's folder. ``time_column`` and ``columns`` name its
    columns (``columns`` empty: every other column, in order). ``mode = "series"``: the
    quintic spline through every row, ``ends = "rest"`` (at rest at the first and last row) or
    ``"natural"``; ``mode = "waypoints"``: at rest at each row, minimum-jerk in between. Held
    at the last row's position after it.
    """

    kind: Literal["csv"] = "csv"
    PATH_KEYS = ("file",)
    file: str
    time_column: str = "t"
    columns: list[str] = []
    mode: Literal["series", "waypoints"] = "series"
    ends: Literal["rest", "natural"] = "rest"

    def build(self, plant: Plant, horizon: float = 100.0) -> Reference:
        """The reference this section describes, for ``plant`` and a run of ``horizon`` s."""
        return csv_reference(
            self.file, self.time_column, self.columns or None, self.mode, self.ends
        )


ReferenceConfig = Annotated[
    CircleReferenceConfig
    | FigureEightReferenceConfig
    | LineTurnReferenceConfig
    | SinusoidReferenceConfig
    | PythonReferenceConfig
    | CsvReferenceConfig,
    Field(discriminator="kind"),
]


def _kinds(union: Any) -> dict[str, type[_Section]]:
    members = get_args(get_args(union)[0])
    return {m.model_fields["kind"].default: m for m in members}


PLANT_KINDS = _kinds(PlantConfig)
"""Plant kind -> its table."""
REFERENCE_KINDS = _kinds(ReferenceConfig)
"""Reference kind -> its table."""
