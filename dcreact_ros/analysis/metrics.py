"""Metrics of a reaction (``metrics.json`` of ``../shared/interfaces.md``) and extras for the paper comparison.

The reaction basis
------------------
Displacements and accelerations are split along the rows [d̂, u, w] of the reaction's
basis in the model's base axes (``lwr_link_0`` for the LWR): d̂ the reaction direction, u and
w the two axes completing it (for "x of ``lwr_flange``": the flange's x, y, z at the switch,
fixed from then on). It comes, in this order, from

1. a direction given to the analysis (``direction`` in the axes of ``frame``, default the
   model's ``ee_frame`` like the controller's ``direction_frame``), resolved like the
   controller does (:func:`dcreact_ros.core.controller.resolve_direction`) at the
   reference sample below;
2. the ``basis_base`` of the run's ``/reaction/active``;
3. nothing: the direction-dependent metrics (``direction_base``, ``travel_m``,
   ``off_axis_max_m``, ``peak_accel_mps2``, ``off_axis_peak_accel_mps2``) are null and
   the figures use the base axes.

The time window
---------------
The metrics "after the switch" use the samples from the *reference sample*, the first
``/joint_states`` sample stamped at or after the reaction's ``time_s`` (the state the
first reaction command was computed from), up to the next reaction's switch or the end
of the bag. Without a reaction the reference is the first sample and the window the
whole bag (so ``rotation_max_rad`` is then the largest rotation from the initial
orientation). Displacements are from the flange position at the reference sample,
rotations from its orientation there.

Whole-bag metrics: ``max_torque_ratio`` (``/torque_command`` over the URDF effort
limits), ``max_contact_force_N`` (null when the contact force was zero throughout, i.e.
nothing touched, or the topic is absent), ``cycles`` (distinct ``/joint_states``
samples) and ``late_cycles`` (the simulator's ``late`` counter on its last
``/diagnostics`` status; without one, the states, except the last, for which no command
was recorded).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dcreact_ros.analysis.data import AnalysisError, RunData
from dcreact_ros.analysis.kinematics import DEFAULT_WINDOW, FlangeKinematics, flange_kinematics, rotation_angle
from dcreact_ros.core.model import RobotModel
from dcreact_ros.core.reaction import basis_axis_names, direction_basis, unit_direction

__all__ = [
    "HF_CUTOFF_HZ",
    "HF_SKIP_S",
    "METRIC_KEYS",
    "REST_SPEED_MPS",
    "ReactionBasis",
    "RunAnalysis",
    "analyze_run",
    "compute_extras",
    "compute_metrics",
    "metrics_document",
]

#: Keys of one run in metrics.json, in the order of interfaces.md.
METRIC_KEYS = (
    "strategy",
    "a_des0",
    "direction_base",
    "trigger_time_s",
    "detection_time_s",
    "travel_m",
    "off_axis_max_m",
    "rotation_max_rad",
    "peak_accel_mps2",
    "off_axis_peak_accel_mps2",
    "max_torque_ratio",
    "max_contact_force_N",
    "cycles",
    "late_cycles",
)
#: Lower edge of the "high-frequency" band of the oscillation measure [Hz].
HF_CUTOFF_HZ = 20.0
#: The oscillation measure starts this long after the switch, past the onset transient [s].
HF_SKIP_S = 0.1
#: The flange counts as at rest below this speed [m/s] (the retreat profile's settle speed).
REST_SPEED_MPS = 0.01
# A switch time matches the first state stamped no earlier than this before it [s] (stamps are whole ns).
_STAMP_TOLERANCE_S = 5e-7


@dataclass(frozen=True)
class ReactionBasis:
    """The axes the motion is split along.

    Attributes
    ----------
    basis : (3, 3) array
        Rows [d̂, u, w] in base axes.
    frame : str
        Frame whose axes the rows are (at the reference sample), e.g. ``lwr_flange``.
    axes : tuple of str
        Names of those frame axes, e.g. ("x", "y", "z") or ("z", "x", "y").
    source : str
        ``"given"``, ``"reaction"`` (``/reaction/active``) or ``"base"`` (no direction:
        the base axes x, y, z, for the figures only).
    """

    basis: np.ndarray
    frame: str
    axes: tuple[str, str, str]
    source: str

    @property
    def direction(self) -> np.ndarray:
        """d̂ in base axes."""
        return self.basis[0]

    @property
    def has_direction(self) -> bool:
        return self.source != "base"


@dataclass
class RunAnalysis:
    """Everything computed for one run: kinematics, the split along the basis, metrics and extras.

    Attributes
    ----------
    run : RunData
        The input.
    kinematics : FlangeKinematics
        Flange motion at every sample.
    reaction : dict or None
        The reaction analysed (its ``/reaction/active`` JSON).
    basis : ReactionBasis
        Axes of the split (base axes when there is no direction).
    start, stop : int
        The window: samples ``start`` (the reference sample) to ``stop`` (exclusive).
    displacement : (N, 3) array
        Flange position minus its position at the reference sample, along the basis rows [m].
    acceleration, angular_acceleration : (N, 3) arrays
        Linear [m/s²] and angular [rad/s²] flange acceleration along the basis rows.
    velocity : (N, 3) array
        Linear flange velocity along the basis rows [m/s].
    rotation : (N,) array
        Rotation angle of the flange from its orientation at the reference sample [rad].
    joint_names : tuple of str
        The model's joints: the order of the joint arrays below.
    speed_ratio : (N, n) array
        |q̇_j| / q̇_max,j of every state (the URDF's speed limits).
    torque_ratio : (M, n) array
        ``/torque_command`` over the URDF effort limits, τ_j / τ_max,j (signed).
    residual : (K, n) array
        ``/observer/external_torque`` [Nm].
    thresholds : (n,) array
        Collision thresholds [Nm].
    metrics : dict
        Exactly :data:`METRIC_KEYS`.
    extras : dict
        Further figures for the paper comparison (:func:`compute_extras`).
    """

    run: RunData
    kinematics: FlangeKinematics
    reaction: dict[str, Any] | None
    basis: ReactionBasis
    start: int
    stop: int
    displacement: np.ndarray
    acceleration: np.ndarray
    angular_acceleration: np.ndarray
    velocity: np.ndarray
    rotation: np.ndarray
    joint_names: tuple[str, ...]
    torque_ratio: np.ndarray
    residual: np.ndarray
    thresholds: np.ndarray
    speed_ratio: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    metrics: dict[str, Any] = field(default_factory=dict)
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def strategy(self) -> str | None:
        return None if self.reaction is None else self.reaction.get("strategy")

    @property
    def label(self) -> str:
        """The strategy, or the run's name without a reaction."""
        return self.strategy or self.run.name

    @property
    def reference_time_s(self) -> float:
        return float(self.run.t[self.start])

    @property
    def detection_time_s(self) -> float | None:
        return self.run.events[0].time_s if self.run.events else None

    @property
    def trigger_time_s(self) -> float | None:
        return None if self.reaction is None else float(self.reaction["time_s"])


def _model_columns(run: RunData, model: RobotModel) -> np.ndarray:
    """Column of each model joint in the run's arrays."""
    position = {name: i for i, name in enumerate(run.joint_names)}
    missing = [j for j in model.joint_names if j not in position]
    if missing:
        raise AnalysisError(f"run {run.name!r} lacks the model's joints {missing}")
    return np.array([position[j] for j in model.joint_names], dtype=np.intp)


def _reaction_window(run: RunData, reaction_index: int) -> tuple[dict[str, Any] | None, int, int]:
    reaction = run.reaction(reaction_index)
    if reaction is None:
        if reaction_index != 0 and run.reactions:
            raise AnalysisError(f"run {run.name!r} has {len(run.reactions)} reactions, no index {reaction_index}")
        return None, 0, run.t.size
    try:
        switch = float(reaction["time_s"])
    except (KeyError, TypeError, ValueError) as exc:
        raise AnalysisError(f"run {run.name!r}: /reaction/active has no valid time_s: {reaction!r}") from exc
    start = int(np.searchsorted(run.t, switch - _STAMP_TOLERANCE_S))
    if start >= run.t.size:
        raise AnalysisError(f"run {run.name!r}: the switch at {switch} s is after the last state ({run.t[-1]} s)")
    stop = run.t.size
    index = reaction_index % len(run.reactions)
    if index + 1 < len(run.reactions):
        following = float(run.reactions[index + 1].get("time_s", math.inf))
        stop = max(int(np.searchsorted(run.t, following - _STAMP_TOLERANCE_S)), start + 1)
    return reaction, start, stop


def _resolve_basis(
    model: RobotModel,
    q_ref: np.ndarray,
    reaction: dict[str, Any] | None,
    direction: Sequence[float] | None,
    frame: str | None,
) -> ReactionBasis:
    if direction is not None:
        frame = frame or model.ee_frame  # as the controller's default direction_frame
        try:
            vector = unit_direction(np.asarray(direction, dtype=float))
        except ValueError as exc:
            raise AnalysisError(f"direction: {exc}") from exc
        if frame not in model.frame_names():
            raise AnalysisError(f"frame {frame!r} is not a frame of the URDF")
        rotation, _ = model.frame_pose(q_ref, frame)
        # As the controller does (resolve_direction): the frame's own completing axes, taken at the reference.
        return ReactionBasis(direction_basis(vector) @ rotation.T, frame, basis_axis_names(vector), "given")
    if reaction is not None and reaction.get("basis_base") is not None:
        try:
            rows = np.asarray(reaction["basis_base"], dtype=float)
        except (TypeError, ValueError):
            rows = np.zeros(0)
        if rows.shape != (3, 3) or not np.isfinite(rows).all():
            raise AnalysisError(f"/reaction/active basis_base is not a 3×3 matrix: {reaction['basis_base']!r}")
        # Older records without 'frame'/'axes' gave the basis in base axes, named after the direction.
        names = reaction.get("axes") or basis_axis_names(rows[0])
        if len(names) != 3:
            raise AnalysisError(f"/reaction/active axes must name 3 axes: {names!r}")
        axes = (str(names[0]), str(names[1]), str(names[2]))
        return ReactionBasis(rows, str(reaction.get("frame") or model.base_frame), axes, "reaction")
    return ReactionBasis(np.eye(3), model.base_frame, ("x", "y", "z"), "base")


def analyze_run(
    run: RunData,
    model: RobotModel,
    *,
    direction: Sequence[float] | None = None,
    frame: str | None = None,
    reaction_index: int = 0,
    window: int = DEFAULT_WINDOW,
    kinematics: FlangeKinematics | None = None,
) -> RunAnalysis:
    """Kinematics, the split along the reaction basis, metrics and extras of one run.

    Parameters
    ----------
    run : RunData
        The run.
    model : RobotModel
        The arm (``RobotModel.from_urdf(urdf_path())``).
    direction : (3,) sequence, optional
        Reaction direction to analyse along, in ``frame`` axes (see the module docstring);
        by default the one of ``/reaction/active``.
    frame : str, optional
        URDF frame of ``direction`` (default the model's ``ee_frame``).
    reaction_index : int
        Which reaction of the bag (0 = the first).
    window : int
        Averaging window of the q̈ estimate [samples] (:mod:`dcreact_ros.analysis.kinematics`).
    kinematics : FlangeKinematics, optional
        Already computed flange kinematics of this run (skips the model pass).

    Returns
    -------
    RunAnalysis

    Raises
    ------
    AnalysisError
        On a malformed direction, an unknown frame or an unusable reaction record.
    """
    columns = _model_columns(run, model)
    q, dq = run.q[:, columns], run.dq[:, columns]
    reaction, start, stop = _reaction_window(run, reaction_index)
    basis = _resolve_basis(model, q[start], reaction, direction, frame)
    if kinematics is None:
        kinematics = flange_kinematics(model, run.t, q, dq, window=window)
    rows = basis.basis.T
    analysis = RunAnalysis(
        run=run,
        kinematics=kinematics,
        reaction=reaction,
        basis=basis,
        start=start,
        stop=stop,
        displacement=(kinematics.position - kinematics.position[start]) @ rows,
        acceleration=kinematics.acceleration @ rows,
        angular_acceleration=kinematics.angular_acceleration @ rows,
        velocity=kinematics.velocity @ rows,
        rotation=rotation_angle(kinematics.rotation[start], kinematics.rotation),
        joint_names=model.joint_names,
        torque_ratio=run.command[:, columns] / model.effort_limit,
        residual=run.residual[:, columns],
        thresholds=run.thresholds[columns],
        speed_ratio=np.abs(dq) / model.velocity_limit,
    )
    analysis.metrics = _metrics(analysis)
    analysis.extras = compute_extras(analysis)
    return analysis


def compute_metrics(
    run: RunData,
    model: RobotModel,
    *,
    direction: Sequence[float] | None = None,
    frame: str | None = None,
    reaction_index: int = 0,
    window: int = DEFAULT_WINDOW,
) -> dict[str, Any]:
    """The metrics of one run, exactly the keys of ``metrics.json`` (:data:`METRIC_KEYS`).

    Parameters are those of :func:`analyze_run`. Values are plain Python (float, int,
    list, None), ready for JSON.
    """
    return analyze_run(
        run, model, direction=direction, frame=frame, reaction_index=reaction_index, window=window
    ).metrics


def _late_cycles(run: RunData) -> tuple[int, str]:
    values = run.sim_diagnostics
    if values is not None and "late" in values:
        try:
            return int(values["late"]), "diagnostics"
        except ValueError:
            pass
    # Every state but the last should have had its command (the last one's may come after the recording stopped).
    return int(np.count_nonzero(~np.isin(run.t[:-1], run.command_t))), "commands"


def _metrics(a: RunAnalysis) -> dict[str, Any]:
    run, s, e = a.run, a.start, a.stop
    directional = a.basis.has_direction
    disp, acc = a.displacement[s:e], a.acceleration[s:e]
    force = None
    if run.contact_force is not None and run.contact_force.size:
        peak = float(np.linalg.norm(run.contact_force, axis=1).max())
        force = peak if peak > 0.0 else None
    reaction = a.reaction or {}
    a_des0 = reaction.get("a_des0")
    metrics: dict[str, Any] = {
        "strategy": reaction.get("strategy"),
        "a_des0": None if a_des0 is None else float(a_des0),
        "direction_base": a.basis.direction.tolist() if directional else None,
        "trigger_time_s": a.trigger_time_s,
        "detection_time_s": a.detection_time_s,
        "travel_m": float(disp[:, 0].max()) if directional else None,
        "off_axis_max_m": np.abs(disp[:, 1:]).max(axis=0).tolist() if directional else None,
        "rotation_max_rad": float(a.rotation[s:e].max()),
        "peak_accel_mps2": float(acc[:, 0].max()) if directional else None,
        "off_axis_peak_accel_mps2": np.abs(acc[:, 1:]).max(axis=0).tolist() if directional else None,
        "max_torque_ratio": float(np.abs(a.torque_ratio).max()) if a.torque_ratio.size else None,
        "max_contact_force_N": force,
        "cycles": int(run.t.size),
        "late_cycles": _late_cycles(run)[0],
    }
    assert tuple(metrics) == METRIC_KEYS
    return metrics


def _high_frequency(t: np.ndarray, x: np.ndarray, cutoff_hz: float) -> np.ndarray:
    """The part of x (N, k) above ``cutoff_hz``: ideal high-pass by FFT at the median sampling period.

    The record starts and (normally) ends at rest, so its periodic extension has no jump
    that would leak into the high band.
    """
    dt = float(np.median(np.diff(t)))
    spectrum = np.fft.rfft(x, axis=0)
    spectrum[np.fft.rfftfreq(t.size, dt) < cutoff_hz] = 0.0
    return np.fft.irfft(spectrum, n=t.size, axis=0)


def compute_extras(
    a: RunAnalysis, *, hf_cutoff_hz: float = HF_CUTOFF_HZ, hf_skip_s: float = HF_SKIP_S
) -> dict[str, Any]:
    """Figures for the paper comparison that are not part of ``metrics.json``.

    Keys
    ----
    reference_time_s, window_end_s : float
        The window of the "after the switch" metrics [s].
    basis_source, frame, axes : str, str, list of str
        Where the basis came from and which frame axes its rows are.
    max_speed_mps : float or None
        Largest flange speed along the direction in the window [m/s] (the paper's ż_max).
    final_travel_m : float or None
        Displacement along the direction at the end of the window [m].
    time_to_rest_s : float or None
        From the reference sample until the flange speed stays below
        :data:`REST_SPEED_MPS` for the rest of the window [s]; None if it is still moving
        at the end, 0 if it never moved.
    contact_onset_s : float or None
        First stamp of a non-zero ``/sim/contact_force`` [s].
    detection_delay_s : float or None
        First collision event minus the contact onset [s].
    reaction_delay_s : float or None
        Switch minus the first collision event, for a reaction caused by a collision [s].
    hf_accel_rms_mps2, hf_accel_energy_m2ps3 : list of 3 floats, or None
        RMS [m/s²] and energy ∫ a_hf² dt [m²/s³] of the linear flange acceleration above
        ``hf_cutoff_hz`` along the three basis axes, from ``hf_skip_s`` after the switch
        (past the onset, which alone is broadband) to the end of the window: how much it
        oscillates. None when that interval is empty.
    hf_cutoff_hz, hf_skip_s : float
        The band and the skipped onset [Hz], [s].
    max_residual_ratio : float or None
        Largest |r_j| / r_limit,j over the bag.
    reaction_end_s : float or None
        When the reaction ended (the first POST_REACTION after the switch): where a_des reached zero
        for the ``linear`` and ``pulse`` profiles, where the flange came to rest for ``retreat`` [s].
    travel_at_reaction_end_m, off_axis_at_reaction_end_m : float, list of 2 floats, or None
        Displacement along the direction and across it at that moment [m].
    final_off_axis_m : list of 2 floats or None
        Displacement across the direction at the end of the window (at rest, if it came to rest) [m].
    peak_joint_speed_ratio, peak_joint_speed_joint : float or None, str or None
        Largest |q̇_j| / q̇_max,j in the window, and the joint: above 1 no real LWR could have done it
        (its speed monitoring stops the arm at 1.2).
    thresholds_nm, thresholds_source : list of float, str
        The collision thresholds used and where they came from.
    late_cycles_source, states_without_command : str, int
        Where ``late_cycles`` came from; states (except the last) with no recorded command.
    dropped_states : int
        Repeated or non-increasing ``/joint_states`` stamps dropped while loading.
    accel_window_samples : int
        Averaging window of the q̈ estimate.
    """
    run, s, e = a.run, a.start, a.stop
    t = run.t
    directional = a.basis.has_direction
    speed = np.linalg.norm(a.kinematics.velocity[s:e], axis=1)
    moving = np.flatnonzero(speed >= REST_SPEED_MPS)
    if moving.size == 0:
        rest: float | None = 0.0
    elif moving[-1] + 1 >= speed.size:
        rest = None
    else:
        rest = float(t[s + moving[-1] + 1] - t[s])
    onset = None
    if run.contact_force is not None and run.contact_force.size:
        touching = np.flatnonzero(np.linalg.norm(run.contact_force, axis=1) > 0.0)
        onset = float(run.contact_t[touching[0]]) if touching.size else None  # type: ignore[index]
    detection = a.detection_time_s
    trigger = a.trigger_time_s
    cause = (a.reaction or {}).get("cause")
    hf_start = int(np.searchsorted(t, t[s] + hf_skip_s - _STAMP_TOLERANCE_S))
    hf_rms = hf_energy = None
    if t.size >= 4 and hf_start < e:
        high = _high_frequency(t, a.acceleration, hf_cutoff_hz)[hf_start:e]
        dt = float(np.median(np.diff(t)))
        hf_rms = np.sqrt(np.mean(high**2, axis=0)).tolist()
        hf_energy = (np.sum(high**2, axis=0) * dt).tolist()
    residual_ratio = None
    if a.residual.size:
        residual_ratio = float((np.abs(a.residual) / a.thresholds).max())
    end_s = next(
        (
            c.time_s
            for c in run.controller_states
            if c.state == "POST_REACTION" and c.time_s is not None and c.time_s >= t[s]
        ),
        None,
    )
    at_end = None if end_s is None else min(int(np.searchsorted(t, end_s - _STAMP_TOLERANCE_S)), t.size - 1)
    peak_speed = peak_joint = None
    if a.speed_ratio.size and e > s:
        window = a.speed_ratio[s:e]
        row, joint = np.unravel_index(int(np.argmax(window)), window.shape)
        peak_speed, peak_joint = float(window[row, joint]), a.joint_names[joint]
    _late, late_source = _late_cycles(run)
    return {
        "run": run.name,
        "bag": None if run.path is None else str(run.path),
        "reference_time_s": float(t[s]),
        "window_end_s": float(t[e - 1]),
        "basis_source": a.basis.source,
        "frame": a.basis.frame,
        "axes": list(a.basis.axes),
        "max_speed_mps": float(a.velocity[s:e, 0].max()) if directional else None,
        "reaction_end_s": end_s,
        "travel_at_reaction_end_m": float(a.displacement[at_end, 0]) if directional and at_end is not None else None,
        "off_axis_at_reaction_end_m": a.displacement[at_end, 1:].tolist()
        if directional and at_end is not None
        else None,
        "final_off_axis_m": a.displacement[e - 1, 1:].tolist() if directional else None,
        "peak_joint_speed_ratio": peak_speed,
        "peak_joint_speed_joint": peak_joint,
        "final_travel_m": float(a.displacement[e - 1, 0]) if directional else None,
        "time_to_rest_s": rest,
        "contact_onset_s": onset,
        "detection_delay_s": None if detection is None or onset is None else detection - onset,
        "reaction_delay_s": trigger - detection
        if trigger is not None and detection is not None and cause == "collision"
        else None,
        "hf_accel_rms_mps2": hf_rms,
        "hf_accel_energy_m2ps3": hf_energy,
        "hf_cutoff_hz": hf_cutoff_hz,
        "hf_skip_s": hf_skip_s,
        "max_residual_ratio": residual_ratio,
        "thresholds_nm": run.thresholds.tolist(),
        "thresholds_source": run.thresholds_source,
        "late_cycles_source": late_source,
        "states_without_command": int(np.count_nonzero(~np.isin(t[:-1], run.command_t))),
        "dropped_states": run.dropped_states,
        "accel_window_samples": a.kinematics.window,
    }


def metrics_document(scenario: str, analyses: Sequence[RunAnalysis]) -> dict[str, Any]:
    """The ``metrics.json`` document: ``{"scenario": ..., "runs": [metrics, ...]}``."""
    return {"scenario": scenario, "runs": [dict(a.metrics) for a in analyses]}
