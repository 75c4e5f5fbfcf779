"""The compiled core's declared layouts: one table each of parameter, state, signal and summary
slots, from which every name tuple, index map and index constant is derived.

A slot is (name, width, unit, description).  Its width is 1, or one of the declared dimensions
:data:`JOINTS` (``n_joints``: joint angles, torques, per-joint gains) and :data:`TASK`
(``task_dim``: positions, forces, momenta, per-axis gains), resolved by a :class:`Dims` (the
planar 2R: two joints, a 2-D task).  A vector slot's name is a template whose ``{}`` is filled
with each component's label (``1, 2, ...`` for joints, ``x, y, z`` for the task):
``kp_{}`` is ``kp_x, kp_y``, ``theta{}_0`` is ``theta1_0, theta2_0``; a signal of width > 1
keeps one name for its block of rows.  A slot with fixed ``parts`` (the arm's parameters) is a
block the kernel reads as a slice: its index constant is the block's start.

* :data:`PARAM_SLOTS`: the packed parameter vector ``P`` (``SimConfig.packed`` fills it by name).
* :data:`STATE_FLOAT_SLOTS`, :data:`STATE_INT_SLOTS`, :data:`STATE_BOOL_SLOTS`: the loop
  state that :func:`~momsafe_cli.sim.kernel.run_steps` carries from step to step, after the
  header slot ``step``: the layout of a state snapshot, and the fields of the record
  (:data:`STATE_DTYPE`, all floats) through which the loop reads and writes its state; each
  slot declares its start value.
* :data:`SIGNAL_SLOTS`: the recorded signals, one row of ``rec`` per component.
* :data:`SUMMARY_SLOTS`: the figures the kernel writes into ``summ`` (docs/model.md §6).

The compiled kernel reads ``P``, ``rec`` and ``summ`` through module-level integer constants
(numba compiles them in as constants): a block of :mod:`momsafe_cli.sim.kernel` generated from
these tables (:func:`constants_source`; ``python -m momsafe_cli.sim.slots --write`` rewrites
it) that the kernel checks against them when it is imported.  This module is plain Python:
describing a run (``sim/config.py``) needs no compiled code.
"""

from __future__ import annotations

import argparse
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

NAN = math.nan
#: Dimension of a joint-space slot (one component per joint).
JOINTS = "joints"
#: Dimension of a task-space slot (one component per task coordinate).
TASK = "task"

#: The arm's packed parameters (``ArmParams.as_array``, ``robot/arm.py``) and their units;
#: the kernel passes them as one slice to ``arm_constants``.
ARM_PARTS = (("l1", "m"), ("l2", "m"), ("m1", "kg"), ("m2", "kg"), ("r1", "m"), ("r2", "m"),
             ("I1", "kg*m^2"), ("I2", "kg*m^2"), ("g", "m/s^2"))
#: The tissue's parameters (``TissueParams``, ``tissue/model.py``) in the Table I system.
TISSUE_PARTS = (("gamma1", "N/mm^3"), ("gamma2", "N/mm^4"), ("gamma3", "N/mm^4"),
                ("c2", "N*s/mm"), ("c3", "N*s/mm"))


@dataclass(frozen=True)
class Dims:
    """The dimensions the slot widths resolve against.

    Parameters
    ----------
    n_joints : int
        Joints of the arm [-].
    task_dim : int
        Coordinates of the task (the controlled point's position) [-], at most 3.
    """

    n_joints: int = 2
    task_dim: int = 2

    def size(self, width: int | str) -> int:
        """Components of a slot of ``width`` [-]."""
        if width == JOINTS:
            return self.n_joints
        if width == TASK:
            return self.task_dim
        assert isinstance(width, int) and width >= 1, width
        return width

    def labels(self, width: int | str) -> tuple[str, ...]:
        """The component labels of a slot of ``width``: ``1, 2, ...`` or ``x, y, z``."""
        if width == TASK:
            return tuple("xyz"[: self.task_dim])
        return tuple(str(i + 1) for i in range(self.size(width)))


#: The planar 2R of the paper (Table II): two joints, a task in the arm's plane.
PLANAR_2R = Dims(n_joints=2, task_dim=2)


@dataclass(frozen=True)
class Slot:
    """One declared slot.

    Parameters
    ----------
    name : str
        Its name; for a vector slot of a table whose components are named, a template with
        ``{}`` for the component's label.
    width : int or {JOINTS, TASK}
        Components [-], or the dimension they follow.
    unit : str
        Unit of every component (``-``: dimensionless, a code or a count).
    description : str
        What it holds.
    parts : tuple of str
        Fixed component names of a block read as a slice (then ``width`` is their number).
    initial : float
        A state slot's value at the start of a run, unless the kernel sets it from the start
        pose (those say so in their description).
    """

    name: str
    width: int | str
    unit: str
    description: str
    parts: tuple[str, ...] = ()
    initial: float = 0.0

    def size(self, dims: Dims) -> int:
        return len(self.parts) if self.parts else dims.size(self.width)

    def components(self, dims: Dims) -> tuple[str, ...]:
        """The names of its components at ``dims``."""
        if self.parts:
            return self.parts
        if "{}" in self.name:
            return tuple(self.name.format(label) for label in dims.labels(self.width))
        assert self.size(dims) == 1, f"vector slot {self.name!r} needs a '{{}}' template"
        return (self.name,)


def _p(name, width, unit, description):
    return Slot(name, width, unit, description)


#: Codes of the strategies in the ``strategy`` slot (the ``none`` case without the
#: compensator is ``none`` with ``compensator`` = 0).
STRATEGY_CODES = {"none": 0, "adjust": 1, "safe-stop": 2, "bounded": 3}
#: Observer codes: the paper's (eqs. 13–15) and the generalized-momentum residual (§9.1).
OBSERVER_CODES = {"paper": 0, "residual": 1}

#: The packed parameter vector: the arm (first, so the arm's functions get a slice), the gains,
#: the limits, the tissue, the scenario and the strategy, then the controller's model of the arm
#: (``ctrl_*``: the plant's unless ``--model-error``), the contact geometry, the environment,
#: the human side, the non-idealities, the bounds of divergence, the observer (the paper's or
#: the residual one, docs/model.md §9.1) and the ``bounded`` strategy's parameters (§9.4).
PARAM_SLOTS = (
    Slot("arm", len(ARM_PARTS), "m, kg, kg*m^2, m/s^2",
         "the plant's link parameters (Table II; robot/arm.py ArmParams)",
         parts=tuple(n for n, _u in ARM_PARTS)),
    _p("kp_{}", TASK, "1/s^2", "integral gain K_p on ∫e (eq. 19)"),
    _p("kd_{}", TASK, "1/s", "proportional gain K_d on e (eq. 19)"),
    _p("k1_{}", TASK, "1/s^2", "observer integral gain K1 (eqs. 13–15)"),
    _p("k2_{}", TASK, "1/s", "observer proportional gain K2 (eqs. 13–15)"),
    _p("gc", 1, "rad/s", "pseudo-derivative cut-off g_c (eq. 26)"),
    _p("alpha", 1, "1/kg^2", "regularisation threshold α of eq. 27 on det(J M⁻¹ Jᵀ)"),
    _p("L_index_{}", TASK, "N*s", "momentum limit L_index per task axis (eq. 18)"),
    *(_p(f"tissue_{n}", 1, u, f"tissue parameter {n} (Table I system; stiffnesses scaled "
                              f"by tissue_scale)") for n, u in TISSUE_PARTS),
    *(_p(f"n{i}", 1, "-", f"tissue stiffness exponent n{i}") for i in (1, 2, 3)),
    _p("surface_x", 1, "m", "x of the environment plane's point s"),
    _p("strategy", 1, "-", "safety strategy (STRATEGY_CODES)"),
    _p("compensator", 1, "-", "1: p_ref = M̄ v_ref − L̂_ext; 0: p_ref = M̄ v_ref"),
    _p("safe_stop_force", 1, "N", "|F̂| threshold of the safe-stop baseline"),
    _p("safe_stop_armed_from", 1, "s", "the safe stop is armed from this time"),
    _p("free_motion_end", 1, "s", "end of the free motion the tracking error is taken over"),
    _p("theta{}_0", JOINTS, "rad", "start joint angles"),
    Slot("ctrl", len(ARM_PARTS), "m, kg, kg*m^2, m/s^2",
         "the controller's model of the arm (the plant's times 1 + model_error)",
         parts=tuple(f"ctrl_{n}" for n, _u in ARM_PARTS)),
    _p("ctrl_exact", 1, "-", "1: the controller sees the plant exactly (no encoder model, no "
                             "model error)"),
    _p("geometry", 1, "-", "contact geometry (sim/contact.py GEOMETRIES)"),
    _p("surface_y", 1, "m", "y of the environment plane's point s"),
    _p("normal_{}", TASK, "-", "inward unit normal u of the plane (a free human moves along it)"),
    _p("limb_c{}", TASK, "m", "centre of the limb's cross-section (circle geometry)"),
    _p("limb_r", 1, "m", "radius of the limb's cross-section"),
    _p("environment", 1, "-", "force law (sim/environment.py: TISSUE or LINEAR)"),
    _p("env_k", 1, "N/m", "stiffness k of the linear law"),
    _p("env_c", 1, "N*s/m", "damping c of the linear law"),
    _p("human_free", 1, "-", "1: the human is a free mass behind the environment"),
    _p("human_mass", 1, "kg", "effective mass m_H of the body region"),
    _p("encoder_resolution", 1, "rad", "quantisation step of the angles the controller reads"),
    _p("friction_coulomb", 1, "N*m", "Coulomb friction τ_c of each joint of the plant"),
    _p("friction_viscous", 1, "N*m*s/rad", "viscous friction of each joint of the plant"),
    _p("delay", 1, "-", "control steps the torque reaches the joints late"),
    _p("max_joint_speed", 1, "rad/s", "a joint faster than this counts as diverged"),
    _p("reach", 1, "m", "the arm's reach (the setpoint beyond it diverges)"),
    _p("observer", 1, "-", "observer of the contact (OBSERVER_CODES)"),
    _p("ko_{}", JOINTS, "1/s", "residual observer gain K_O per joint (§9.1)"),
    _p("contact_on", 1, "N*m", "|r| above which the contact monitor detects a contact"),
    _p("contact_off", 1, "N*m", "|r| below which it releases it"),
    _p("model_uncertainty", 1, "-", "ε_max of the free-motion fit r ≈ ε̂ τ_f"),
    _p("fit_window", 1, "s", "forgetting time constant of that fit"),
    _p("singular_floor", 1, "m", "floor λ of the singular values of J"),
    _p("reaction_time", 1, "s", "reaction time T_r of the bounded strategy (§9.2)"),
    _p("retreat_speed", 1, "m/s", "retreat speed of the bounded strategy (§9.3)"),
    _p("retreat_clearance", 1, "m", "how far the retreat goes on after the release"),
    _p("retreat_brake_time", 1, "s", "time constant of the approach to the retreat goal"),
    _p("max_retreat", 1, "m", "longest retreat"),
)

#: Recorded signals: one row of ``rec`` per component, each signal a contiguous block.
SIGNAL_SLOTS = (
    Slot("t", 1, "s", "time"),
    Slot("theta", JOINTS, "rad", "joint angles θ"),
    Slot("dtheta", JOINTS, "rad/s", "joint velocities θ'"),
    Slot("x", TASK, "m", "end-effector position"),
    Slot("x_d", TASK, "m", "desired position (the frozen setpoint after a safe stop)"),
    Slot("x_adj", TASK, "m", "adjustment offset"),
    Slot("F_ext", TASK, "N", "force of the environment on the end effector (for a contact on a "
                             "link its end-effector equivalent J⁻ᵀ τ_ext, what the observer "
                             "estimates)"),
    Slot("L_ext", TASK, "N*s", "true external momentum ∫F_ext dt"),
    Slot("L_hat", TASK, "N*s", "observer estimate L̂_ext"),
    Slot("F_hat", TASK, "N", "observer force estimate M̄ K1 x̃"),
    Slot("tau", JOINTS, "N*m", "joint torque"),
    Slot("dx", TASK, "m/s", "end-effector velocity"),
    Slot("delta", 1, "mm", "penetration into the environment"),
    Slot("contact_point", TASK, "m", "contact point (the end effector for a plane; on a link "
                                     "for a limb)"),
    Slot("F_contact", TASK, "N", "force of the environment on the arm at the contact point"),
    Slot("tau_ext", JOINTS, "N*m", "joint torque of the contact force, J_cᵀ F_contact"),
    Slot("L_contact", TASK, "N*s", "∫F_contact dt: minus the momentum delivered to the human"),
    Slot("human_shift", 1, "m", "displacement of a free human along the contact normal"),
    Slot("tau_hat", JOINTS, "N*m", "joint-space estimate of τ_ext: the residual r (residual "
                                   "observer) or Jᵀ F̂ (the paper's)"),
    Slot("L_bound", 1, "N*s", "the bounded strategy's bound Λ on the momentum delivered by the "
                              "end of unloading (NaN for the other strategies)"),
)

#: Summary slots written by the kernel (read by name in ``closed_loop._summaries``; NaN where a
#: figure does not apply).
SUMMARY_SLOTS = (
    Slot("free_rms_mm", 1, "mm", "RMS tracking error of the free motion"),
    Slot("free_max_mm", 1, "mm", "largest tracking error of the free motion"),
    Slot("peak_L", 1, "N*s", "peak |L_c|, the momentum delivered to the human"),
    Slot("peak_Lhat_contact", 1, "N*s", "peak |L̂_ext| from the first contact on"),
    Slot("adjust_t", 1, "s", "when the adjustment first engaged"),
    Slot("peak_F", 1, "N", "peak contact force"),
    Slot("final_F", 1, "N", "contact force at the end"),
    Slot("final_{}_mm", TASK, "mm", "end-effector position at the end"),
    Slot("obs_rms", 1, "N*s", "RMS of L̂_ext − L_ext"),
    Slot("free_peak_Lhat", 1, "N*s", "peak |L̂_ext| before the first contact"),
    Slot("steady_err_mm", 1, "mm", "x tracking error at the end, in contact"),
    Slot("first_contact_t", 1, "s", "time of the first contact force"),
    Slot("safe_stop_t", 1, "s", "when the safe stop froze the setpoint"),
    Slot("obs_peak", 1, "N*s", "peak |L̂_ext − L_ext|"),
    Slot("peak_ratio", 1, "-", "peak max_i |L̂_i| / L_index,i in contact"),
    Slot("final_speed", 1, "m/s", "end-effector speed at the end"),
    Slot("peak_Lhat", 1, "N*s", "peak |L̂_ext| over the run"),
    Slot("free_peak_Fhat", 1, "N", "peak |F̂| before the first contact"),
    Slot("peak_L_ext", 1, "N*s", "peak |L_ext|"),
    Slot("peak_Lc_{}", TASK, "N*s", "peak |L_c| per axis"),
    Slot("max_retreat_mm", 1, "mm", "largest retreat from the first contact along its normal"),
    Slot("final_joint_speed", 1, "rad/s", "largest joint speed at the end"),
    Slot("diverge_reason", 1, "-", "why the run diverged (kernel REASON_*; 0: it did not)"),
    Slot("end_t", 1, "s", "time the run ended"),
    Slot("human_velocity", 1, "m/s", "a free human's velocity at the end"),
    Slot("bounded_t", 1, "s", "when the bounded strategy triggered"),
    Slot("detect_t", 1, "s", "first contact the contact monitor detected"),
    Slot("peak_bound", 1, "N*s", "peak of the bounded strategy's bound Λ"),
)

#: The loop over a URDF chain (:mod:`momsafe_cli.sim.chain_kernel`) reads the 2R's parameters
#: and these after them: the limb of a spatial scenario and the null-space posture
#: (docs/model.md §11.2, §12).
CHAIN_PARAM_SLOTS = PARAM_SLOTS + (
    _p("limb_a{}", TASK, "m", "one end of the limb capsule's axis (capsule geometry)"),
    _p("limb_b{}", TASK, "m", "its other end"),
    _p("control", 1, "-", "1: the controller drives the joints; 0: τ = 0 (the free chain)"),
    _p("posture", 1, "-", "1: the posture torque N τ0 holds the redundant joints at θ_0"),
    _p("kq_{}", JOINTS, "N*m/rad", "posture stiffness K_q"),
    _p("dq_{}", JOINTS, "N*m*s/rad", "posture damping D_q"),
)
#: ... and its summary: the 2R's, then the figures only a chain gives.
CHAIN_SUMMARY_SLOTS = SUMMARY_SLOTS + (
    Slot("effective_mass_kg", 1, "kg", "the robot's effective mass along the contact normal at "
                                       "the first contact, 1/(nᵀ J_c M⁻¹ J_cᵀ n)"),
)

#: The loop state carried from one step to the next, floats (stored as they are).  Squared
#: peaks and sums hold squared norms whose roots the summary takes.  The last three are kept
#: for the snapshot's users (maps/snapshot.py): what decides whether a run's L_index changes its
#: pre-contact motion (the adjustment engages when |L̂_i| > L_index,i, eq. 18; the bounded
#: strategy triggers when Λ >= L_index while a contact is detected, docs/model.md §9.2).
STATE_FLOAT_SLOTS = (
    Slot("th{}", JOINTS, "rad", "joint angles θ of the plant (set from the start pose)"),
    Slot("w{}", JOINTS, "rad/s", "joint velocities θ'"),
    Slot("s1", 1, "-", "sin θ1 (set from the start pose, as are c1, s2, c2)"),
    Slot("c1", 1, "-", "cos θ1"),
    Slot("s2", 1, "-", "sin θ2"),
    Slot("c2", 1, "-", "cos θ2"),
    Slot("{}", TASK, "m", "end-effector position x of the plant (set from the start pose)"),
    Slot("{}h", TASK, "m", "observer state x̂ (x̂(0) = x(0))"),
    Slot("i{}", TASK, "m*s", "observer state ∫x̃ dt"),
    Slot("ie{}", TASK, "m*s", "controller state ∫e dt"),
    Slot("{}adj", TASK, "m", "adjustment offset x_adj"),
    Slot("z{}", JOINTS, "N*m*s", "pseudo-derivative state z (τ_ref(0) = 0)"),
    Slot("f2", 1, "N", "tissue Maxwell branch force f2"),
    Slot("f3", 1, "N", "tissue Maxwell branch force f3"),
    Slot("shift", 1, "m", "a free human's displacement s_H along the normal"),
    Slot("vh", 1, "m/s", "a free human's velocity"),
    Slot("p0{}", JOINTS, "N*m*s", "residual observer: generalized momentum at the start"),
    Slot("oi{}", JOINTS, "N*m*s", "residual observer state I = ∫(τ + ∂K/∂θ − G + r) dt"),
    Slot("hh{}", JOINTS, "N*m*s", "∫r dt while a contact is detected"),
    Slot("rr{}", JOINTS, "N*m", "joint-space estimate of τ_ext (model-error part removed)"),
    Slot("hx{}", JOINTS, "N*m*s", "lag-free joint impulse ĥ of the contact"),
    Slot("tf{}", JOINTS, "N*m", "commanded torque through the observer's lag τ_f"),
    Slot("fs{}", 2, "N^2*m^2", "the two weighted sums S1, S2 of the free-motion fit r ≈ ε̂ τ_f"),
    Slot("{}q", TASK, "m", "end effector where the monitor last saw no contact"),
    Slot("{}qd", TASK, "m", "... frozen at the latest detection"),
    Slot("vd{}", TASK, "m/s", "end-effector velocity at the latest detection"),
    Slot("{}tr", TASK, "m", "start of the retreat"),
    Slot("w{}", TASK, "-", "direction of the retreat"),
    Slot("sr", 1, "m", "arc length of the retreat"),
    Slot("dsr", 1, "m/s", "its rate"),
    Slot("goal", 1, "m", "retreat goal"),
    Slot("bound", 1, "N*s", "the bounded strategy's bound Λ (NaN before it is computed)",
         initial=NAN),
    Slot("horizon", 1, "s", "the bound's horizon"),
    Slot("pen", 1, "m", "penetration into the environment (set from the start pose, as are "
                             "s_on, q, n, link and F)"),
    Slot("s_on", 1, "m", "distance of the contact point along its link"),
    Slot("q{}", TASK, "m", "contact point"),
    Slot("n{}", TASK, "-", "inward contact normal"),
    Slot("F", 1, "N", "normal contact force"),
    Slot("L{}", TASK, "N*s", "∫F_ext dt (end-effector equivalent)"),
    Slot("Lc{}", TASK, "N*s", "∫F_contact dt"),
    Slot("fz{}", TASK, "m", "the setpoint frozen by a safe stop"),
    Slot("flip_sign", 1, "-", "sign of sin θ2 once the elbow-flip test is armed"),
    Slot("free_ss", 1, "m^2", "sum of squared free-motion errors"),
    Slot("free_max", 1, "m^2", "largest squared free-motion error"),
    Slot("peak_L", 1, "N^2*s^2", "peak |L_c|²"),
    Slot("peak_Lext", 1, "N^2*s^2", "peak |L_ext|²"),
    Slot("peak_lc{}", TASK, "N*s", "peak |L_c,i|"),
    Slot("peak_Lh_c", 1, "N^2*s^2", "peak |L̂|² in contact"),
    Slot("free_peak_Lh", 1, "N^2*s^2", "peak |L̂|² before contact"),
    Slot("free_peak_Fh", 1, "N^2", "peak |F̂|² before contact"),
    Slot("adjust_t", 1, "s", "when the adjustment first engaged", initial=NAN),
    Slot("peak_F", 1, "N", "peak contact force"),
    Slot("obs_ss", 1, "N^2*s^2", "sum of squared observer errors"),
    Slot("obs_peak", 1, "N^2*s^2", "peak squared observer error"),
    Slot("first_contact", 1, "s", "time of the first contact force", initial=NAN),
    Slot("fc{}", TASK, "m", "end effector at the first contact"),
    Slot("fn{}", TASK, "-", "contact normal at the first contact (the scenario's u before)"),
    Slot("retreat", 1, "m", "largest retreat from the first contact along its normal"),
    Slot("stop_t", 1, "s", "when the safe stop froze the setpoint", initial=NAN),
    Slot("bounded_t", 1, "s", "when the bounded strategy triggered", initial=NAN),
    Slot("detect_t", 1, "s", "first detection of the contact monitor", initial=NAN),
    Slot("peak_bound", 1, "N*s", "peak of Λ"),
    Slot("peak_ratio", 1, "-", "peak max_i |L̂_i| / L_index,i in contact"),
    Slot("e{}", TASK, "m", "tracking error e"),
    Slot("v{}", TASK, "m/s", "end-effector velocity"),
    Slot("peak_abs_lh{}", TASK, "N*s", "peak |L̂_i| the adjustment loop saw"),
    Slot("peak_detected_bound", 1, "N*s", "peak Λ while a contact was detected", initial=-math.inf),
)
#: The loop state, integers (stored as floats in a snapshot).
STATE_INT_SLOTS = (
    Slot("link", 1, "-", "link of the contact point (1 or 2)"),
    Slot("iseg", 1, "-", "current segment of the desired path"),
    Slot("n_free", 1, "-", "free-motion steps counted"),
    Slot("status", 1, "-", "run status (kernel OK, DIVERGED, SINGULAR)"),
    Slot("reason", 1, "-", "why it diverged"),
    Slot("last", 1, "-", "last step (set to n: the run ends there unless it stops early)"),
    Slot("next_rec", 1, "-", "next step recorded"),
    Slot("row", 1, "-", "last row of rec written", initial=-1.0),
)
#: The loop state, flags (stored as 0.0 / 1.0 in a snapshot).
STATE_BOOL_SLOTS = (
    Slot("detected", 1, "-", "the contact monitor sees a contact"),
    Slot("was_detected", 1, "-", "... it did at the previous step"),
    Slot("detected_ever", 1, "-", "it has detected one"),
    Slot("triggered", 1, "-", "the bounded strategy has triggered"),
    Slot("frozen", 1, "-", "a safe stop froze the setpoint"),
    Slot("flip_armed", 1, "-", "the elbow-flip test is armed"),
    Slot("engaged_seen", 1, "-", "the adjustment has engaged"),
    Slot("in_contact_seen", 1, "-", "a contact force has acted"),
)
#: Header slot of a state snapshot: the step k it was taken at (resuming runs steps k..n).
STATE_HEADER_SLOTS = (Slot("step", 1, "-", "the step the snapshot was taken at (its top)"),)
#: The whole loop state in snapshot order: the 2R kernel's record and the chain loop's flat
#: state (:mod:`momsafe_cli.sim.chain_kernel`, widths from the robot) are both this table.
STATE_SLOTS = STATE_HEADER_SLOTS + STATE_FLOAT_SLOTS + STATE_INT_SLOTS + STATE_BOOL_SLOTS


def names(table, dims: Dims = PLANAR_2R) -> tuple[str, ...]:
    """The component names of ``table`` at ``dims``, in layout order."""
    return tuple(c for s in table for c in s.components(dims))


def columns(table, dims: Dims = PLANAR_2R) -> dict[str, tuple[int, int]]:
    """slot name -> (first index, width) in the layout of ``table`` at ``dims``."""
    out = {}
    i = 0
    for s in table:
        out[s.name] = (i, s.size(dims))
        i += s.size(dims)
    return out


def offsets(table, dims: Dims = PLANAR_2R) -> np.ndarray:
    """Start of each slot of ``table`` in its layout at ``dims``, in table order [-] (what a
    loop whose widths follow the robot reads its slots through: slot i is
    ``array[offsets[i]:offsets[i] + width]``)."""
    out = np.zeros(len(table), dtype=np.int64)
    i = 0
    for k, s in enumerate(table):
        out[k] = i
        i += s.size(dims)
    return out


def slot_index(table, name: str, width: int | str = 1) -> int:
    """Position in ``table`` of the slot ``name`` of ``width`` (names repeat across widths:
    ``w{}`` is the joint velocities and the task's retreat direction)."""
    for k, s in enumerate(table):
        if s.name == name and s.width == width:
            return k
    raise KeyError(f"no slot {name!r} of width {width!r}")


def size(table, dims: Dims = PLANAR_2R) -> int:
    """Components of ``table`` at ``dims`` [-]."""
    return sum(s.size(dims) for s in table)


def _constant(prefix: str, name: str) -> str:
    return prefix + re.sub(r"\W", "_", name).upper()


def constants(dims: Dims = PLANAR_2R) -> dict[str, int]:
    """The kernel's index constants at ``dims``: ``P_*`` (a component of ``P``, or a block's
    start), ``R_*`` (a signal's first row), ``S_*`` (a summary slot), ``X_*`` (a snapshot's
    header and the start of its floats, ints and bools) and the sizes ``N_*``."""
    out: dict[str, int] = {}
    i = 0
    for s in PARAM_SLOTS:
        if s.parts:
            out[_constant("P_", s.name)] = i
            i += s.size(dims)
            continue
        for c in s.components(dims):
            out[_constant("P_", c)] = i
            i += 1
    out["N_P"] = i
    for name, (row, _w) in columns(SIGNAL_SLOTS, dims).items():
        out[_constant("R_", name)] = row
    out["N_SIG"] = sum(s.size(dims) for s in SIGNAL_SLOTS)
    for j, c in enumerate(names(SUMMARY_SLOTS, dims)):
        out[_constant("S_", c)] = j
    out["N_S"] = len(names(SUMMARY_SLOTS, dims))
    out["X_STEP"] = 0
    out["X_FLOATS"] = k = len(STATE_HEADER_SLOTS)
    out["N_X_FLOAT"] = len(names(STATE_FLOAT_SLOTS, dims))
    out["X_INTS"] = k = k + out["N_X_FLOAT"]
    out["N_X_INT"] = len(names(STATE_INT_SLOTS, dims))
    out["X_BOOLS"] = k = k + out["N_X_INT"]
    out["N_X_BOOL"] = len(names(STATE_BOOL_SLOTS, dims))
    out["N_STATE"] = k + out["N_X_BOOL"]
    return out


#: Markers of the generated block of constants in the kernel's source.
BEGIN = "# ---- BEGIN generated from sim/slots.py (python -m momsafe_cli.sim.slots --write)"
END = "# ---- END generated"
KERNEL = Path(__file__).with_name("kernel.py")


def constants_source(dims: Dims = PLANAR_2R) -> str:
    """The kernel's generated block: one ``NAME = value`` line per constant, between the
    markers :data:`BEGIN` and :data:`END`."""
    lines = [BEGIN] + [f"{k} = {v}" for k, v in constants(dims).items()] + [END]
    return "\n".join(lines) + "\n"


def generated_block(source: str) -> str:
    """The generated block of the kernel ``source`` (markers included), or '' if none."""
    start = source.find(BEGIN)
    stop = source.find(END, start)
    if start < 0 or stop < 0:
        return ""
    return source[start:stop + len(END)] + "\n"


def check_constants(namespace: dict, dims: Dims = PLANAR_2R) -> None:
    """Raise if the index constants in ``namespace`` (the kernel's) are not the tables'."""
    want = constants(dims)
    stale = sorted(k for k, v in want.items() if namespace.get(k) != v)
    if stale:
        raise RuntimeError(f"the kernel's slot constants are stale ({', '.join(stale[:5])} ...): "
                           f"run python -m momsafe_cli.sim.slots --write")


#: Derived layouts at the 2R's dimensions (what the kernel, the configuration and the result
#: read by name).
P_NAMES = names(PARAM_SLOTS)
P_INDEX = {n: i for i, n in enumerate(P_NAMES)}
SIGNAL_COLS = columns(SIGNAL_SLOTS)
S_NAMES = names(SUMMARY_SLOTS)
S_INDEX = {n: i for i, n in enumerate(S_NAMES)}
STATE_NAMES = names(STATE_HEADER_SLOTS + STATE_FLOAT_SLOTS + STATE_INT_SLOTS + STATE_BOOL_SLOTS)
X_INDEX = {n: i for i, n in enumerate(STATE_NAMES)}
STATE_FLOATS = names(STATE_FLOAT_SLOTS)
STATE_INTS = names(STATE_INT_SLOTS)
STATE_BOOLS = names(STATE_BOOL_SLOTS)
#: A state snapshot's slots as a record of floats: the loop's state is that record, a view of
#: the snapshot's memory (the ints and flags held as whole floats and 0.0 / 1.0).
STATE_DTYPE = np.dtype([(n, np.float64) for n in STATE_NAMES])
#: The declared start values of the slots (:attr:`Slot.initial`).
STATE_INITIAL = np.array(
    [s.initial for s in STATE_HEADER_SLOTS + STATE_FLOAT_SLOTS + STATE_INT_SLOTS
     + STATE_BOOL_SLOTS for _c in s.components(PLANAR_2R)], dtype=float)
#: The recorded signals as (name, width, unit, description).
SIGNALS = tuple((s.name, s.size(PLANAR_2R), s.unit, s.description) for s in SIGNAL_SLOTS)


def _main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Print, or write into the kernel's source, the "
                                             "kernel's generated index constants.")
    ap.add_argument("--write", action="store_true", help=f"rewrite the block in {KERNEL.name}")
    args = ap.parse_args(argv)
    block = constants_source()
    if not args.write:
        print(block, end="")
        return 0
    from momsafe_cli.atomic import write_text_atomic

    text = KERNEL.read_text(encoding="utf-8")
    old = generated_block(text)
    if not old:
        raise SystemExit(f"{KERNEL}: no generated block (markers {BEGIN!r} ... {END!r})")
    write_text_atomic(KERNEL, text.replace(old, block))
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
