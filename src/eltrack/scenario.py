"""Scenario files: TOML validated into typed, frozen objects, with errors that name the key.

A scenario fixes everything a run needs: the plant and its uncertainty, the disturbance, the
reference, the controller with every gain and its network, and the simulation settings. Every
value the paper fixes or notes §5 defaults is a key (see ``scenarios/paper_usv.toml``).

Each section's ``kind`` selects its model class (a tagged union), and each model knows how to
build its component.
"""

from __future__ import annotations

import copy
import math
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from .controllers.base import Controller, input_scale_matrix
from .controllers.computed_torque import computed_torque_controller
from .controllers.gain_rules import (
    input_scale,
    matched_pd_gains,
    matched_pid_gains,
    matched_sliding_gains,
)
from .controllers.pid import pid_controller
from .controllers.ranb import ranb_controller
from .controllers.sliding_mode import sliding_mode_controller
from .nn.rbf import RBFNetwork
from .plants.arm2 import arm2_plant
from .plants.base import ModelUnavailableError, Plant, shipped_file
from .plants.usv import usv_plant
from .references import (
    Reference,
    circle_reference,
    figure_eight_reference,
    sinusoid_reference,
)
from .sim.record import record_bytes
from .sim.simulate import MAX_RECORD_BYTES, steps_for

__all__ = [
    "Scenario",
    "NotApplicableError",
    "ScenarioError",
    "builtin_scenarios",
    "load_scenario",
    "parse_overrides",
]


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the file or key and the problem."""


class NotApplicableError(ScenarioError):
    """A section that cannot be built for this plant (a model-based controller on a plant
    without the model it needs), as opposed to a value that is wrong."""


Gain = float | list[float] | list[list[float]]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


def _positive_gain(value: Any) -> Any:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 and not arr > 0:
        raise ValueError("must be positive")
    if arr.ndim == 1 and not np.all(arr > 0):
        raise ValueError("every diagonal entry must be positive")
    if arr.ndim == 2:
        if arr.shape[0] != arr.shape[1] or not np.allclose(arr, arr.T):
            raise ValueError("a matrix gain must be square and symmetric")
        if np.min(np.linalg.eigvalsh(arr)) <= 0:
            raise ValueError("must be positive definite")
    return value


# --- plants -------------------------------------------------------------------------------


class Disturbance(_Section):
    """``d_i(t) = offset_i + sin_amplitude_i sin(w_i t) + cos_amplitude_i cos(w_i t)``."""

    offset: list[float] = [0.0, 0.0, 0.1]
    sin_amplitude: list[float] = [0.5, 0.0, 0.0]
    cos_amplitude: list[float] = [0.0, -0.1, 0.0]
    frequency: list[float] = [1.0, 1.0, 1.0]


class UsvPlantConfig(_Section):
    """CyberShip II with uncertainty factors (notes §1) and a body-frame disturbance."""

    kind: Literal["usv"] = "usv"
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

    def build(self) -> Plant:
        """The plant this section describes."""
        d = self.disturbance
        for name in ("offset", "sin_amplitude", "cos_amplitude", "frequency"):
            if len(getattr(d, name)) != 3:
                raise ScenarioError(f"plant.disturbance.{name}: needs 3 entries")
        return usv_plant(
            parameters=self.parameters,
            mass_factor=self.mass_factor,
            coriolis_factor=self.coriolis_factor,
            damping_factor=self.damping_factor,
            disturbance_offset=tuple(d.offset),
            disturbance_sin=tuple(d.sin_amplitude),
            disturbance_cos=tuple(d.cos_amplitude),
            disturbance_frequency=tuple(d.frequency),
            initial_eta=tuple(self.initial_position),
            initial_nu=tuple(self.initial_velocity),
        )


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
        from .plants.urdf import urdf_plant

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

    ``module``: a ``.py`` file (relative to the working directory) or an importable module.
    Either ``factory`` names a function returning an eltrack Plant, called with ``options``;
    or ``inertia``, ``coriolis``, ``gravity`` (and ``disturbance_function``) name the
    functions of eq. (1), run with this section's initial state, factors and disturbance.
    ``execution``: ``"auto"`` (compiled when every function is ``numba.njit``),
    ``"compiled"``, or ``"interpreted"`` (called back from the compiled loop).
    """

    kind: Literal["python"] = "python"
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
        from .plants.el import el_plant
        from .plants.user import call_factory, load_user_module, user_function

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
    UsvPlantConfig | Arm2PlantConfig | UrdfPlantConfig | PythonPlantConfig,
    Field(discriminator="kind"),
]


# --- references ---------------------------------------------------------------------------


class CircleReferenceConfig(_Section):
    """The paper's circle with heading along the tangent."""

    kind: Literal["circle"] = "circle"
    radius: float = Field(5.0, gt=0)
    angular_rate: float = 0.2
    center: list[float] = [0.0, 0.0]
    heading_offset: float = math.pi / 2

    def build(self, plant: Plant) -> Reference:
        """The reference this section describes, for ``plant``."""
        if len(self.center) != 2:
            raise ScenarioError("reference.center: needs 2 entries")
        return circle_reference(
            self.radius, self.angular_rate, tuple(self.center), self.heading_offset
        )


class FigureEightReferenceConfig(_Section):
    """Figure-eight ``[c_x + A sin wt, c_y + B sin 2wt]`` with heading along the tangent."""

    kind: Literal["figure_eight"] = "figure_eight"
    x_amplitude: float = Field(6.0, gt=0)
    y_amplitude: float = Field(3.0, gt=0)
    angular_rate: float = Field(0.1, gt=0)
    center: list[float] = [0.0, 0.0]

    def build(self, plant: Plant) -> Reference:
        """The reference this section describes, for ``plant``."""
        if len(self.center) != 2:
            raise ScenarioError("reference.center: needs 2 entries")
        return figure_eight_reference(
            self.x_amplitude, self.y_amplitude, self.angular_rate, tuple(self.center)
        )


class SinusoidReferenceConfig(_Section):
    """Per coordinate ``p_d = offset + amplitude * sin(angular_frequency * t + phase)``."""

    kind: Literal["sinusoid"] = "sinusoid"
    offset: list[float]
    amplitude: list[float]
    angular_frequency: list[float]
    phase: list[float] = []

    def build(self, plant: Plant) -> Reference:
        """The reference this section describes, for ``plant``."""
        for name in ("offset", "amplitude", "angular_frequency", "phase"):
            size = len(getattr(self, name))
            if size != plant.n and not (name == "phase" and size == 0):
                raise ScenarioError(
                    f"reference.{name}: has {size} entries, the plant has {plant.n} coordinates"
                )
        return sinusoid_reference(
            self.offset, self.amplitude, self.angular_frequency, self.phase or None
        )


ReferenceConfig = Annotated[
    CircleReferenceConfig | FigureEightReferenceConfig | SinusoidReferenceConfig,
    Field(discriminator="kind"),
]


# --- controllers --------------------------------------------------------------------------


class RBFConfig(_Section):
    """Network of eq. (10): centers uniform in a box (notes §5), one width for every node."""

    # The upper bound keeps a typo from allocating a network that cannot fit in memory.
    nodes: int = Field(50, ge=1, le=100_000)
    position_box: list[float] = [-10.0, 10.0]
    velocity_box: list[float] = [-2.0, 2.0]
    width: float = Field(3.0, gt=0)
    seed: int = Field(0, ge=0)

    @field_validator("position_box", "velocity_box")
    @classmethod
    def _interval(cls, v: list[float]) -> list[float]:
        if len(v) != 2 or not v[0] <= v[1]:
            raise ValueError("needs [lower, upper] with lower <= upper")
        return v

    def build(self, n: int) -> RBFNetwork:
        """The network for ``n`` generalized coordinates (input ``Z = [p; v]``)."""
        lower = [self.position_box[0]] * n + [self.velocity_box[0]] * n
        upper = [self.position_box[1]] * n + [self.velocity_box[1]] * n
        return RBFNetwork.uniform_box(self.nodes, lower, upper, self.width, self.seed)


class RanbControllerConfig(_Section):
    """The paper's law (16) with adaptive laws (17)-(21); defaults from Section 4 / notes §5."""

    kind: Literal["ranb"] = "ranb"
    K1: Gain = 6.0
    K2: Gain = 27.0
    sigma: float = Field(0.35, gt=0)
    Gamma_W: float | list[float] = 7.0
    Gamma_C1: Gain = 1e-4
    Gamma_C2: Gain = 1e-4
    gamma_tau: float = Field(1e-3, gt=0)
    gamma_d: float = Field(1e-3, gt=0)
    C1_hat_init: Literal["zero"] | list[list[float]] = "zero"
    C2_hat_init: Literal["nominal"] | list[list[float]] = "nominal"
    W_hat_init: float = 0.0
    lambda_tau_init: float = Field(0.0, ge=0)
    lambda_d_init: float = Field(0.0, ge=0)
    use_network: bool = True
    adapt: bool = True
    use_psi: bool = True
    # 0: the paper's law. In (0, 1): the guarded variant, |f| <= loop_guard (notes §5).
    loop_guard: float = Field(0.0, ge=0.0, lt=1.0)
    # 0: the paper's law. σ_L > 0: Ioannou's σ-modification (leakage) on every estimate
    # (notes §4), not the paper's "sigma" (the dead-zone width above).
    leakage: float = Field(0.0, ge=0.0)
    # 0: the paper's law. In (0, 1): the projection of (18) that keeps Ĉ2 invertible,
    # |Ĉ2(0)^-1 (Ĉ2 - Ĉ2(0))|_F <= c2_bound (notes §5).
    c2_bound: float = Field(0.0, ge=0.0, lt=1.0)
    rbf: RBFConfig = RBFConfig()

    _check_gains = field_validator("K1", "K2", "Gamma_W", "Gamma_C1", "Gamma_C2")(_positive_gain)

    def build(self, plant: Plant) -> Controller:
        """The controller this section describes, for ``plant``."""
        n = plant.n
        C1 = None if self.C1_hat_init == "zero" else np.asarray(self.C1_hat_init, float)
        C2 = (
            plant.nominal_inverse_inertia
            if self.C2_hat_init == "nominal"
            else np.asarray(self.C2_hat_init, float)
        )
        return ranb_controller(
            n,
            self.rbf.build(n),
            K1=np.asarray(self.K1, float),
            K2=np.asarray(self.K2, float),
            sigma=self.sigma,
            Gamma_W=np.asarray(self.Gamma_W, float),
            Gamma_C1=np.asarray(self.Gamma_C1, float),
            Gamma_C2=np.asarray(self.Gamma_C2, float),
            gamma_tau=self.gamma_tau,
            gamma_d=self.gamma_d,
            C1_hat_init=C1,
            C2_hat_init=C2,
            W_hat_init=self.W_hat_init,
            lambda_tau_init=self.lambda_tau_init,
            lambda_d_init=self.lambda_d_init,
            use_network=self.use_network,
            adapt=self.adapt,
            use_psi=self.use_psi,
            loop_guard=self.loop_guard,
            leakage=self.leakage,
            c2_bound=self.c2_bound,
        )


# Baselines of the comparison (docs/baselines.md). Default gains follow the rule of
# controllers/gain_rules.py for the paper's K1 = 6, K2 = 27: the same nominal closed loop.
_PID = matched_pid_gains(6.0, 27.0)
_PD = matched_pd_gains(6.0, 27.0)
_SMC = matched_sliding_gains(6.0, 27.0)
InputScale = Literal["nominal"] | float | list[float] | list[list[float]]


def _input_scale(value: Any, plant: Plant, n: int) -> np.ndarray:
    """A baseline's ``input_scale`` as its B, checked under the scenario's own key (the
    builders' argument is named B)."""
    return input_scale_matrix(
        input_scale(value, plant.nominal_inverse_inertia, n), n, "input_scale"
    )


class PidControllerConfig(_Section):
    """PID on the generalized coordinates, optional feed-forward of p_d'' (controllers/pid.py)."""

    kind: Literal["pid"] = "pid"
    Kp: Gain = _PID["Kp"]
    Ki: Gain = _PID["Ki"]
    Kd: Gain = _PID["Kd"]
    feedforward: bool = True
    input_scale: InputScale = "nominal"

    _check_gains = field_validator("Kp", "Ki", "Kd")(_positive_gain)

    def build(self, plant: Plant) -> Controller:
        """The controller this section describes, for ``plant``."""
        n = plant.n
        return pid_controller(
            n,
            Kp=np.asarray(self.Kp, float),
            Ki=np.asarray(self.Ki, float),
            Kd=np.asarray(self.Kd, float),
            B=_input_scale(self.input_scale, plant, n),
            feedforward=self.feedforward,
        )


class ComputedTorqueControllerConfig(_Section):
    """Computed torque with the plant's nominal EL model (controllers/computed_torque.py)."""

    kind: Literal["computed_torque"] = "computed_torque"
    Kp: Gain = _PD["Kp"]
    Kd: Gain = _PD["Kd"]

    _check_gains = field_validator("Kp", "Kd")(_positive_gain)

    def build(self, plant: Plant) -> Controller:
        """The controller this section describes, for ``plant`` (its nominal model)."""
        return computed_torque_controller(
            plant, Kp=np.asarray(self.Kp, float), Kd=np.asarray(self.Kd, float)
        )


class SlidingModeControllerConfig(_Section):
    """Model-free sliding mode on s = z2 (controllers/sliding_mode.py).

    ``switching_gain`` defaults to the rule of ``sliding_mode.switching_gain_rule`` on the
    paper's scenario (three entries: a plant of another size states its own);
    ``boundary_layer = "balance"`` means φ = η / Λ.
    """

    kind: Literal["sliding_mode"] = "sliding_mode"
    switching: Literal["sign", "saturation"] = "saturation"
    Lambda: Gain = _SMC["Lambda"]
    K: Gain = _SMC["K"]
    switching_gain: float | list[float] = [0.47, 0.46, 0.47]
    boundary_layer: Literal["balance"] | float | list[float] = "balance"
    input_scale: InputScale = "nominal"

    _check_gains = field_validator("Lambda", "K")(_positive_gain)

    def build(self, plant: Plant) -> Controller:
        """The controller this section describes, for ``plant``."""
        n = plant.n
        return sliding_mode_controller(
            n,
            switching_gain=np.asarray(self.switching_gain, float),
            boundary_layer=(
                None if self.boundary_layer == "balance" else np.asarray(self.boundary_layer)
            ),
            switching=self.switching,
            Lambda=np.asarray(self.Lambda, float),
            K=np.asarray(self.K, float),
            B=_input_scale(self.input_scale, plant, n),
        )


class BaselinesConfig(_Section):
    """Gains of the baselines ``eltrack compare`` runs next to the paper's law."""

    pid: PidControllerConfig = PidControllerConfig()
    computed_torque: ComputedTorqueControllerConfig = ComputedTorqueControllerConfig()
    sliding_mode: SlidingModeControllerConfig = SlidingModeControllerConfig()


ControllerConfig = Annotated[
    RanbControllerConfig
    | PidControllerConfig
    | ComputedTorqueControllerConfig
    | SlidingModeControllerConfig,
    Field(discriminator="kind"),
]


# --- the whole scenario ---------------------------------------------------------------------


class SimulationConfig(_Section):
    """Fixed-step RK4 settings (notes §5) and what to record."""

    dt: float = Field(1e-3, gt=0)
    horizon: float = Field(100.0, gt=0)
    # At most int64's largest: the kernels count steps in int64 (a larger value records the
    # first and the last sample only, like any value beyond the run's steps).
    record_every: int = Field(10, ge=1, le=2**63 - 1)
    late_start: float = Field(20.0, ge=0)


class Scenario(_Section):
    """A complete, validated scenario."""

    name: str = "scenario"
    description: str = ""
    plant: PlantConfig = UsvPlantConfig()
    reference: ReferenceConfig = CircleReferenceConfig()
    controller: ControllerConfig = RanbControllerConfig()
    simulation: SimulationConfig = SimulationConfig()
    baselines: BaselinesConfig = BaselinesConfig()

    @field_validator("name")
    @classmethod
    def _plain_name(cls, v: str) -> str:
        # The name is the default output folder (out/<name>) and a part of file names.
        if not v.strip() or v in (".", "..") or "/" in v or "\\" in v or "\0" in v:
            raise ValueError("must be a plain name, no path (it names the output folder)")
        return v

    def to_toml(self) -> str:
        """The scenario as TOML text, every value explicit but the baselines' gains it did not
        state (it reloads to an equal scenario, which ``eltrack compare`` treats alike)."""
        data = self.model_dump(mode="python")
        # A baseline gain left unstated is set by the rule of docs/baselines.md from this
        # scenario's own K1 and K2 (and the plant, for the switching gain); written out, the
        # defaults (the ship's gains) would become stated ones and replace the rule's.
        stated = self.baselines.model_dump(mode="python", exclude_unset=True)
        stated = {name: table for name, table in stated.items() if table}
        if stated:
            data["baselines"] = stated
        else:
            del data["baselines"]
        return tomli_w.dumps(data)

    def build(self) -> tuple[Plant, Reference, Controller]:
        """Build plant, reference and controller; errors name the section at fault."""
        # Overflow is reported by the plant's own check, not as numpy's warnings.
        with np.errstate(over="ignore", invalid="ignore"):
            plant = _in_section("plant", self.plant.build)
        reference = _in_section("reference", self.reference.build, plant)
        controller = _in_section("controller", self.controller.build, plant)
        if reference.n != plant.n:
            raise ScenarioError(
                f"reference: has {reference.n} coordinates, the plant has {plant.n}"
            )
        try:
            # The simulator's own rule (dt and horizon are positive by their fields).
            steps = steps_for(self.simulation.horizon, self.simulation.dt)
        except ValueError as exc:
            raise ScenarioError(f"simulation.{exc}") from None
        needed = record_bytes(
            plant.n,
            plant.actuator_size,
            plant.state_size,
            controller.state_size,
            steps,
            self.simulation.record_every,
        )
        if needed > MAX_RECORD_BYTES:
            raise ScenarioError(
                f"simulation.record_every: the recorded series would need "
                f"{needed / 2**30:.1f} GiB (limit {MAX_RECORD_BYTES / 2**30:.0f} GiB); "
                "record fewer samples or shorten the run"
            )
        return plant, reference, controller

    def with_overrides(self, overrides: dict[str, Any], label: str = "--set") -> Scenario:
        """A new scenario with dotted-key overrides applied (validated again).

        ``label`` names where the keys came from in the error of a malformed one.
        """
        # Only the keys that were set (and every section's kind, the tag of its union): the
        # new scenario states what this one stated plus the overrides, as
        # load_scenario(source, overrides) would (the comparison fills the baseline gains a
        # scenario does not state by its rule).
        data = self.model_dump(mode="python", exclude_unset=True)
        _restore_kinds(data, self.model_dump(mode="python"))
        _apply_overrides(data, overrides, label)
        return _validate(data, "override")


def _in_section(section: str, fn: Any, *args: Any) -> Any:
    try:
        return fn(*args)
    except ScenarioError:
        raise
    except ModelUnavailableError as exc:
        raise NotApplicableError(f"{section}: {exc}") from None
    except (ValueError, FileNotFoundError, ArithmeticError) as exc:
        # ArithmeticError: a value within its type's range whose arithmetic overflows (a box
        # of 1e308 on each side) is bad input like any other.
        msg = str(exc)
        raise ScenarioError(
            f"{section}.{msg}" if ":" in msg.split()[0] else f"{section}: {msg}"
        ) from None


def _branch_at(loc: tuple[Any, ...]) -> int | None:
    """Index of the first union branch in an error's location (``float``, ``list[float]``,
    ``literal['nominal']``: pydantic's names of the alternatives of a union), or None."""
    for i, part in enumerate(loc):
        if isinstance(part, str) and ("[" in part or part in ("float", "int", "str", "bool")):
            return i
    return None


def _format_error(err: ValidationError, source: str) -> str:
    errors = err.errors()
    first = errors[0]
    group = [first]
    at = _branch_at(first["loc"])
    if at is not None:
        # A value that several types accept (a gain: a number, a vector or a matrix) fails
        # once per alternative; the deepest failure is the one that looked inside the value
        # (a NaN entry of a matrix), the others only say it is not of their type.
        prefix = first["loc"][:at]
        group = [e for e in errors if e["loc"][:at] == prefix and _branch_at(e["loc"]) == at]
        first = max(group, key=lambda e: len(e["loc"]))
        if len({len(e["loc"]) for e in group}) == 1:
            # No alternative looked inside the value: each says what it would have taken
            # ("'nominal' or a valid list" rather than only the first).
            said = list(dict.fromkeys(e["msg"] for e in group))
            first = {
                **first,
                "msg": " or ".join(
                    [said[0], *(m.removeprefix("Input should be ") for m in said[1:])]
                ),
            }
    parts = tuple(p for i, p in enumerate(first["loc"]) if i != at)
    loc = ".".join(
        str(p) for i, p in enumerate(parts) if not _is_union_tag(p, parts[i - 1] if i else None)
    )
    if first["type"] == "extra_forbidden":
        what = "unknown key"
    elif first["type"] == "union_tag_invalid":
        expected = first.get("ctx", {}).get("expected_tags")
        what = f"unknown kind {first['input'].get('kind')!r}"
        what += f" (the kinds: {expected})" if expected else ""
        loc = loc or "kind"
    else:
        what = first["msg"].removeprefix("Value error, ")
        if "input" in first and not isinstance(first["input"], dict):
            what += f" (got {first['input']!r})"
    extra = len(errors) - len(group)
    more = f" (and {extra} more problem{'s' if extra > 1 else ''})" if extra else ""
    return f"{source}: {loc}: {what}{more}"


def _is_union_tag(part: Any, parent: Any = None) -> bool:
    # Under [baselines] a name like "pid" is a table, not the tag of a tagged union.
    return isinstance(part, str) and part in _ALL_KINDS and parent != "baselines"


_ALL_KINDS = {
    "usv",
    "circle",
    "ranb",
    "figure_eight",
    "pid",
    "computed_torque",
    "sliding_mode",
    "arm2",
    "urdf",
    "python",
    "sinusoid",
}


def _validate(data: dict[str, Any], source: str) -> Scenario:
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(_format_error(err, source)) from None


def _set_dotted(data: dict[str, Any], key: str, value: Any, label: str = "--set") -> None:
    parts = key.split(".")
    if not all(parts):
        raise ScenarioError(f"{label} {key}: malformed key")
    if "[" in key:
        name = key.split("[")[0]
        raise ScenarioError(
            f"{label} {key}: a list is set whole ({label} '{name}=[...]'); an [index] is for "
            "a campaign's [[vary]] keys"
        )
    node = data
    for depth, part in enumerate(parts[:-1]):
        child = node.get(part)
        if child is None:
            child = {}
            # A section the scenario leaves out has its defaults, kind included: the tag
            # of its union must come with the first key set in it.
            kind = _default_kind(part) if depth == 0 else None
            if kind is not None:
                child["kind"] = kind
            node[part] = child
        if not isinstance(child, dict):
            raise ScenarioError(f"{label} {key}: {part} is a value, not a table")
        node = child
    if parts[-1] == "kind" and len(parts) == 2 and parts[0] in Scenario.model_fields:
        default = Scenario.model_fields[parts[0]].default
        if node.get("kind", getattr(default, "kind", None)) != value:
            # A new kind keeps none of the old kind's keys: it starts from the scenario's
            # [baselines.<kind>] table when there is one (controllers), else its defaults.
            template = data.get("baselines", {}).get(value, {}) if parts[0] == "controller" else {}
            node.clear()
            node.update(copy.deepcopy(template))
    if len(parts) == 1 and isinstance(value, dict) and "kind" not in value:
        # A section set whole as a table (`--set 'controller={sigma=0.1}'`) replaces it, as
        # any table value does, and keeps the section's kind: the tag of its union, which a
        # table without one would lose.
        current = node.get(parts[0])
        kind = current.get("kind") if isinstance(current, dict) else None
        kind = kind or _default_kind(parts[0])
        if kind is not None:
            value = {"kind": kind, **value}
    node[parts[-1]] = value


def _default_kind(section: str) -> str | None:
    """The kind of a top-level section's default (``ranb`` for ``controller``), if it has one."""
    field = Scenario.model_fields.get(section)
    return getattr(getattr(field, "default", None), "kind", None)


def _restore_kinds(data: dict[str, Any], full: dict[str, Any]) -> None:
    if "kind" in full:
        data.setdefault("kind", full["kind"])
    for key, value in data.items():
        if isinstance(value, dict) and isinstance(full.get(key), dict):
            _restore_kinds(value, full[key])


def python_value(value: Any) -> Any:
    """numpy scalars and arrays as the Python numbers and lists a scenario holds (a value from
    ``np.linspace`` in a user's loop), elsewhere unchanged."""
    if isinstance(value, (np.generic, np.ndarray)):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [python_value(v) for v in value]
    if isinstance(value, dict):
        return {k: python_value(v) for k, v in value.items()}
    return value


def _apply_overrides(
    data: dict[str, Any], overrides: dict[str, Any], label: str | Mapping[str, str] = "--set"
) -> None:
    # Kinds first: switching a section's kind resets it, so its other keys apply afterwards.
    for key in sorted(overrides, key=lambda k: not k.endswith(".kind")):
        where = label if isinstance(label, str) else label.get(key, "--set")
        _set_dotted(data, key, python_value(overrides[key]), where)


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """Parse ``KEY=VALUE`` strings; VALUE is read as TOML (``0.1``, ``[1, 2]``, ``true``),
    falling back to a plain string."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ScenarioError(f"--set {item!r}: expected KEY=VALUE")
        raw = raw.strip()
        try:
            parsed = tomllib.loads(f"v = {raw}")
        except tomllib.TOMLDecodeError as exc:
            # A bare word is a string (`--set reference.kind=circle`); what starts like a
            # list, a table or a quoted string and does not parse is a typo, not a word.
            if raw[:1] in ("[", "{", '"', "'"):
                raise ScenarioError(f"--set {key}: {raw!r} is not a TOML value ({exc})") from None
            parsed = {"v": raw}
        if len(parsed) != 1:
            raise ScenarioError(f"--set {key}: {raw!r} holds more than one value")
        out[key] = parsed["v"]
    return out


# Scenario and campaign files are a few kilobytes; a path that reads on past this (/dev/zero,
# a wrong file) is refused rather than read into memory for ever.
MAX_TOML_BYTES = 16 << 20


def read_text(path: Path, label: str) -> str:
    """A TOML file's text: UTF-8, as TOML requires; :class:`ScenarioError` naming ``label``
    and the first byte that is not, or saying that the file is too large."""
    with path.open("rb") as fh:
        data = fh.read(MAX_TOML_BYTES + 1)
    if len(data) > MAX_TOML_BYTES:
        raise ScenarioError(f"{label}: over {MAX_TOML_BYTES >> 20} MB, not a TOML file of eltrack")
    try:
        # Line ends as text mode reads them (a campaign is told apart by its file's text).
        return data.decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            f"{label}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at position "
            f"{exc.start}); TOML files are UTF-8"
        ) from None


def parse_toml(text: str, label: str) -> dict[str, Any]:
    """TOML text as a dict; :class:`ScenarioError` naming ``label`` when it is malformed."""
    try:
        # An editor's byte-order mark is not TOML, and carries nothing.
        return tomllib.loads(text.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{label}: malformed TOML: {exc}") from None


def builtin_scenarios() -> dict[str, str]:
    """Names of the shipped scenarios and their one-line descriptions."""
    out = {}
    folder = resources.files("eltrack") / "scenarios"
    for entry in sorted(folder.iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text())
            out[entry.name[:-5]] = str(data.get("description", ""))
    return out


def load_scenario(
    source: str | Path,
    overrides: dict[str, Any] | None = None,
    *,
    labels: Mapping[str, str] | None = None,
) -> Scenario:
    """Load a scenario from a TOML file or a built-in name, apply overrides, validate.

    Parameters
    ----------
    source : str or Path
        A path to a TOML file, or the name of a built-in scenario (``eltrack scenarios``).
    overrides : dict, optional
        Dotted keys to values, e.g. ``{"controller.sigma": 0.1}``.
    labels : mapping, optional
        Where an override came from, by key, for the error of a malformed key (default
        ``--set``; a campaign spec's ``[set]`` table names itself).

    Raises
    ------
    ScenarioError
        Missing file, malformed TOML, unknown key, wrong type, out-of-range value.
    """
    path = Path(source)
    entry = resources.files("eltrack") / "scenarios" / f"{source}.toml"
    # A bare built-in name is the built-in, whatever the working directory holds.
    if shipped_file(source, entry) is None and (path.suffix == ".toml" or path.exists()):
        if path.is_dir():
            raise ScenarioError(f"{path}: is a folder, not a scenario file")
        # Read whatever exists and is not a folder: a pipe too (`eltrack run <(...)`).
        if not path.exists():
            raise ScenarioError(f"{path}: file not found")
        label = str(path)
        text = read_text(path, label)
        default_name = path.stem
    else:
        if not entry.is_file():
            names = ", ".join(builtin_scenarios())
            raise ScenarioError(f"{source}: no such file or built-in scenario (built-in: {names})")
        text = entry.read_text()
        label = f"{source} (built-in)"
        default_name = source
    data = parse_toml(text, label)
    # A file without a name is named for itself (its default output folder, its titles).
    data.setdefault("name", default_name)
    # A section without a kind is of its default's kind, as a section left out is.
    for section, table in data.items():
        kind = _default_kind(section) if isinstance(table, dict) else None
        if kind is not None:
            table.setdefault("kind", kind)
    _apply_overrides(data, overrides or {}, labels or "--set")
    return _validate(data, label)
