"""The paper's studies as scenarios: what each run starts, drives and records.

Every scenario is a list of runs of the whole node suite (lwr_sim, the observer, the
monitor, the controller and the recorder) that differ in the reaction strategy and
its a_des0, or in the simulated hardware. The paper's own numbers are kept next to
each scenario so that the report can set ours beside them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

__all__ = ["HARDWARE_LIKE", "Q0_EXP", "Q0_SIM", "SCENARIOS", "RunSpec", "Scenario"]

#: The paper's configurations [rad]: Sec. IV (simulation) and Sec. V (experiments).
Q0_SIM = (-0.44, 0.9, 0.68, -1.1, 0.2, -0.4, 1.6)
Q0_EXP = (-0.2, 0.9, -0.21, -1.1, 0.20, 1.14, 0.0)

#: lwr_sim's hardware-like imperfections, seeded: 5 % inertial model error, residual joint
#: friction at 5 % of the Jubien 2014 values (what the LWR's torque loop leaves on the link
#: side), and sensor noise of the order of the LWR's encoders and torque sensors.
HARDWARE_LIKE: dict[str, Any] = {
    "model_error": 0.05,
    "friction_scale": 0.05,
    "noise_q_std": 1e-5,
    "noise_dq_std": 2e-3,
    "noise_tau_std": 0.05,
    "seed": 7,
}


def _cardboard_box_on_a_table(
    box_xy: tuple[float, float], box_size: tuple[float, float, float], table_xy: tuple[float, float]
) -> list[dict[str, Any]]:
    """A 0.3 kg cardboard box (a compliant contact: 3 kN/m, 60 N·s/m) on a 0.2 m table, in world axes."""
    table_height = 0.2
    return [
        {"type": "table", "size": [0.8, 0.8], "height": table_height, "position": list(table_xy)},
        {
            "type": "box",
            "size": list(box_size),
            "position": [box_xy[0], box_xy[1], table_height + box_size[2] / 2],
            "mass": 0.3,
            "friction": 0.6,
            "stiffness": 3000.0,
            "damping": 60.0,
        },
    ]


#: The paper's light "paper box" of Exp. 2, its top 2.5 cm below the flange at q0_exp.
PAPER_BOX = _cardboard_box_on_a_table((-0.6375, 0.2020), (0.2, 0.2, 0.1), (-0.6375, 0.2020))
#: Exp. 3: a box in the path of a motion in x and z.
EXP3_BOX = _cardboard_box_on_a_table((-0.50, 0.2020), (0.3, 0.3, 0.1), (-0.55, 0.2020))


@dataclass(frozen=True)
class RunSpec:
    """One run of a scenario.

    Attributes
    ----------
    label : str
        Name of the run, and of its output folder ``DIR/<label>/``.
    strategy : str
        Reaction strategy.
    a_des0 : float or None
        a_des0 [m/s²]; ``None`` = calibrated so that the initial acceleration along the
        direction equals that of the scenario's reference run.
    controller : mapping
        Extra reaction_controller parameters.
    sim : mapping
        Extra lwr_sim parameters.
    direction, frame : optional
        This run's reaction direction and its URDF frame (a reading of the scenario's direction); by
        default the scenario's.
    reference : str, optional
        Label of the run whose initial acceleration this one matches; by default the scenario's reference.
    """

    label: str
    strategy: str
    a_des0: float | None = None
    controller: Mapping[str, Any] = field(default_factory=dict)
    sim: Mapping[str, Any] = field(default_factory=dict)
    direction: tuple[float, float, float] | None = None
    frame: str | None = None
    reference: str | None = None


@dataclass(frozen=True)
class Scenario:
    """A study: shared set-up and its runs.

    Attributes
    ----------
    name, title : str
        Identifier (``dcreact run NAME``) and a one-line description.
    q0 : tuple of 7 floats
        Start configuration [rad].
    direction : tuple of 3 floats or None
        Reaction direction in ``frame`` axes (``None`` = away from the contact force).
    frame : str
        URDF frame of ``direction``.
    duration_s : float
        Simulated time of every run [s].
    trigger : str
        ``scheduled`` (the controller's trigger_at_s), ``topic`` (the runner publishes
        /reaction/trigger, the paper's manual trigger), ``collision`` or ``none``.
    trigger_time_s : float
        When ``scheduled``/``topic`` trigger [s].
    controller, sim : mappings
        Parameters shared by the runs.
    runs : tuple of RunSpec
    reference : str
        Label of the run whose initial acceleration calibrated runs match.
    paper : mapping
        The paper's numbers, by run label, for the report.
    notes : str
        What differs from the paper and why (for the report).
    """

    name: str
    title: str
    q0: tuple[float, ...]
    direction: tuple[float, float, float] | None
    frame: str
    duration_s: float
    trigger: str
    trigger_time_s: float = 0.1
    controller: Mapping[str, Any] = field(default_factory=dict)
    sim: Mapping[str, Any] = field(default_factory=dict)
    runs: tuple[RunSpec, ...] = ()
    reference: str = ""
    paper: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    notes: str = ""

    def with_overrides(self, **changes: Any) -> Scenario:
        return replace(self, **changes)


_IMPEDANCE = {"initial_mode": "impedance"}

SCENARIOS: dict[str, Scenario] = {
    "sim_sec4": Scenario(
        name="sim_sec4",
        title=(
            "Sec. IV: at rest at q0_sim under PD+, triggered at t = 0.1 s along 'the Cartesian x-direction at the "
            "end-effector', read two ways: x of the flange frame (flange_*), and the base's x at the flange (base_*)"
        ),
        q0=Q0_SIM,
        direction=(1.0, 0.0, 0.0),
        frame="lwr_flange",
        duration_s=1.5,
        trigger="scheduled",
        # The paper's Sec. IV is an ideal simulation: no speed limits. The study (only) turns off the
        # controller's speed guard and lwr_sim's speed stop, and lets the controller's state gate take
        # states up to its largest plausible speed (else a state beyond 3 × a limit is refused, lockstep
        # waits for its command and the controller FAULTs); the report gives every run's peak joint speed
        # against the limits, so that a reader sees what a real arm could not have done.
        controller={"speed_guard_fraction": 0.0, "plausible_speed_factor": 100.0},
        sim={"velocity_stop_factor": 0.0},
        runs=(
            *(
                RunSpec(
                    f"{reading}_{strategy}",
                    strategy,
                    a_des0,
                    direction=(1.0, 0.0, 0.0),
                    frame=frame,
                    reference=f"{reading}_projected",
                )
                for reading, frame in (("flange", "lwr_flange"), ("base", "lwr_link_0"))
                for strategy, a_des0 in (("projected", 30.0), ("unprojected", None), ("projected_exact", None))
            ),
        ),
        reference="projected",
        paper={
            f"{reading}_{strategy}": numbers
            for reading in ("flange", "base")
            for strategy, numbers in (
                ("projected", {"travel_m": 0.2, "off_axis_max_m": [0.002, 0.004]}),
                ("unprojected", {"travel_m": 0.2, "off_axis_max_m": [0.028, 0.060]}),
            )
        },
        notes=(
            "The paper does not publish its a_des profile; ours (dcreact_ros.core.profiles.RetreatProfile) starts at "
            "a_des0, rides a braking curve and brings the flange to rest at retreat_distance = 0.2 m with a 0.4 m/s "
            "speed cap. unprojected and projected_exact get the a_des0 that gives the same initial acceleration along "
            "the direction as projected at 30 m/s² (eq. 6 realises only J_c M⁻¹ N_dyn J_cᵀ Ω_c of a_des), computed "
            "from the model at q0, as the paper matched its peaks by hand. Why projected drifts more than the "
            "paper's 2 / 4 mm: eq. 6 zeroes the torque-driven acceleration of the five other directions exactly, "
            "but not the velocity terms −J_R M⁻¹ C q̇ + J̇_R q̇; these grow like q̇², as does the task acceleration "
            "of a motion over a given distance, so the drift over a given travel does not depend on the speed "
            "(test_closed_loop::test_projected_drift_is_geometric_not_numerical: the same at 0.1 and 0.4 m/s). It "
            "is a property of the path on this arm model (Gaz 2016 link-side inertias), not numerical drift."
        ),
    ),
    "exp1": Scenario(
        name="exp1",
        title="Exp. 1: at rest at q0_exp, manual trigger (/reaction/trigger), direction z of the base",
        q0=Q0_EXP,
        direction=(0.0, 0.0, 1.0),
        frame="lwr_link_0",
        duration_s=1.6,
        trigger="topic",
        controller={"trigger_on_collision": False},
        runs=(
            RunSpec("projected", "projected", 30.0),
            RunSpec("unprojected", "unprojected", 25.8),
            RunSpec("projected_exact", "projected_exact", 25.8),
            RunSpec("projected_imperfect", "projected", 30.0, sim=HARDWARE_LIKE),
            RunSpec("unprojected_imperfect", "unprojected", 25.8, sim=HARDWARE_LIKE),
            RunSpec("projected_exact_imperfect", "projected_exact", 25.8, sim=HARDWARE_LIKE),
        ),
        reference="projected",
        paper={
            "projected_imperfect": {"travel_m": 0.25, "off_axis_max_m": [0.07, 0.005]},
            "unprojected_imperfect": {"travel_m": 0.25, "off_axis_max_m": [0.095, 0.011]},
        },
        notes=(
            "The paper's numbers are from the hardware; we compare them with the runs on lwr_sim's hardware-like "
            "imperfections (5 % inertial model error, 5 % of the identified joint friction, sensor noise; seed 7). "
            "The monitor runs but does not trigger (the reaction is the manual one)."
        ),
    ),
    "exp2": Scenario(
        name="exp2",
        title="Exp. 2: moving down in z under Cartesian impedance into a light box; reflex or projected on detection",
        q0=Q0_EXP,
        direction=(0.0, 0.0, 1.0),
        frame="lwr_link_0",
        duration_s=2.5,
        trigger="collision",
        controller={
            **_IMPEDANCE,
            "trajectory_velocity": [0.0, 0.0, -0.1],
            "trajectory_start_s": 0.2,
            "trajectory_duration_s": 1.5,
            "reaction_timeout_s": 1.5,
        },
        sim={"obstacles": PAPER_BOX},
        runs=(
            RunSpec("reflex_k4", "reflex", None, controller={"k_reflex": [4.0] * 7}),
            RunSpec("reflex_k5", "reflex", None, controller={"k_reflex": [5.0] * 7}),
            RunSpec("projected", "projected", 5.0),
            RunSpec("reflex_k4_imperfect", "reflex", None, controller={"k_reflex": [4.0] * 7}, sim=HARDWARE_LIKE),
            RunSpec("reflex_k5_imperfect", "reflex", None, controller={"k_reflex": [5.0] * 7}, sim=HARDWARE_LIKE),
            RunSpec("projected_imperfect", "projected", 5.0, sim=HARDWARE_LIKE),
        ),
        paper={
            "reflex_k4": {"note": "marginally stable (emergency stop at 1.8 s); at most 0.1 m/s away from the box"},
            "reflex_k5": {"note": "unstable"},
            "projected": {"note": "no stability problem"},
        },
        notes=(
            "The paper's paper box is a 0.3 kg box on a table here; the arm approaches it at 0.1 m/s under the "
            "Cartesian impedance. Detection uses the paper's limits 9, 9, 4, 4, 1.5, 1.5, 1.5 Nm. Every run is "
            "measured along +z (away from the box), the reflex too. The runs are repeated with lwr_sim's "
            "hardware-like imperfections (the paper's experiment is on hardware). On the ideal model the reflex "
            "(τ = K r) accelerates the light link-side wrist past its speed limit within tens of milliseconds "
            "and the controller's speed guard ends it; with the model error the residual is no longer zero in "
            "free motion, τ = K r feeds that error back, and the arm runs away: the reflex depends on the "
            "observer, the projected law (no r in it) does not, which is the paper's point."
        ),
    ),
    "exp3": Scenario(
        name="exp3",
        title="Exp. 3: a dynamic motion in x and z until a collision; projected (30) vs unprojected (23) along z",
        q0=Q0_EXP,
        direction=(0.0, 0.0, 1.0),
        frame="lwr_link_0",
        duration_s=2.0,
        trigger="collision",
        controller={
            **_IMPEDANCE,
            "trajectory_velocity": [0.2, 0.0, -0.2],
            "trajectory_start_s": 0.2,
            "trajectory_duration_s": 1.0,
        },
        sim={"obstacles": EXP3_BOX},
        runs=(
            RunSpec("projected", "projected", 30.0),
            RunSpec("unprojected", "unprojected", 23.0),
            RunSpec("projected_imperfect", "projected", 30.0, sim=HARDWARE_LIKE),
            RunSpec("unprojected_imperfect", "unprojected", 23.0, sim=HARDWARE_LIKE),
            RunSpec("projected_exact_imperfect", "projected_exact", 23.0, sim=HARDWARE_LIKE),
        ),
        paper={
            "projected_imperfect": {"travel_m": 0.2, "off_axis_max_m": [0.06, 0.004]},
            "unprojected_imperfect": {"travel_m": 0.2, "off_axis_max_m": [0.1, 0.007]},
        },
        notes=(
            "The paper does not say where the obstacle was; here the flange moves at 0.2 m/s in +x and −z into the "
            "top of a box, and reacts along +z. The x velocity it has at the switch shows up as off-axis motion: "
            "eq. 6 zeroes the acceleration of the other directions, not their velocity, so under projected the "
            "flange keeps the x speed it had until friction takes it (with the model error alone, no friction, "
            "it coasts 95 mm). projected_exact also feeds back the drift since the switch, and stops it."
        ),
    ),
    "hold": Scenario(
        name="hold",
        title="Hold at q0 for the duration with the hardware-like noise: baseline for noise and false detections",
        q0=Q0_SIM,
        direction=None,
        frame="lwr_link_0",
        duration_s=10.0,
        trigger="none",
        sim=HARDWARE_LIKE,
        runs=(RunSpec("hold", "projected", 30.0),),
        notes="No reaction is triggered; any detection is a false positive.",
    ),
}
