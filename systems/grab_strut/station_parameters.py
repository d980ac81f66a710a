"""The station's parameters and results: what its diagrams are built from, what an episode draws,
the world state that flows from primitive to primitive, and each primitive's parameters and outcome.

Plain dataclasses (and :func:`sample_episode`), apart from the diagrams and the runtime of
:mod:`systems.grab_strut.station`, so that the scenario, the analysis and the tests can read them
without the builder. Units SI (m, s, N, rad) unless a name says otherwise; poses in the world frame
W.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform

from systems.grab_strut.contact import ContactStiffnessRange, sample_contact_stiffness
from systems.grab_strut.controllers import JointPDGains, JointPIGains
from systems.grab_strut.planner import PlannerParameters
from systems.grab_strut.puma560 import (
    ArmDynamicsSample,
    ManipulatorFluctuation,
    sample_arm_dynamics,
)
from systems.grab_strut.scene import SceneParameters, StrutPlacement, StrutPose, sample_strut_pose


@dataclass(frozen=True)
class IntegratorParameters:
    """Error-controlled RK3: target accuracy, largest and smallest step (s), and the speed
    (rad/s or m/s) of any joint beyond which the simulation is a runaway, stopped as a fault
    (the PUMA's joints reach a few rad/s).

    The accuracy is what the instantaneous wrist-sensor reading needs (the PAC feeds it back):
    from 2e-3 on, the reading at rest leaves the contact force by more than the 0.01 N that
    ``tests/systems/grab_strut/test_station.py`` allows, although the mean forces hardly move.
    Longer steps than ``max_step`` save almost nothing: a grasp's steps are bounded by the
    stiffness of the PAC's admittance and of the contact, and at this accuracy a move's steps are
    as well.
    """

    accuracy: float = 1e-3
    max_step: float = 0.02
    min_step: float = 1e-6
    runaway_speed: float = 20.0


@dataclass(frozen=True)
class StationParameters:
    """Everything the station's diagrams are built from."""

    scene: SceneParameters = field(default_factory=SceneParameters)
    pd_gains: JointPDGains = field(default_factory=JointPDGains)
    pi_gains: JointPIGains = field(default_factory=JointPIGains)
    contact: ContactStiffnessRange = field(default_factory=ContactStiffnessRange)
    planner: PlannerParameters = field(default_factory=PlannerParameters)
    integrator: IntegratorParameters = field(default_factory=IntegratorParameters)
    finger_open: float = 0.045
    """Finger half-opening (m) while approaching."""


@dataclass(frozen=True)
class EpisodeRandomness:
    """The distributions an episode's physics is drawn from (the contact interval is the
    station's :attr:`StationParameters.contact`)."""

    placement: StrutPlacement = field(default_factory=StrutPlacement)
    manipulator: ManipulatorFluctuation = field(default_factory=ManipulatorFluctuation)


@dataclass(frozen=True)
class Episode:
    """One episode's physics: true strut pose, arm dynamics factors, contact stiffness (N/m)."""

    strut_pose: StrutPose
    arm_dynamics: ArmDynamicsSample
    contact_stiffness: float


def sample_episode(
    rng: np.random.Generator, parameters: StationParameters, randomness: EpisodeRandomness
) -> Episode:
    """Draw an :class:`Episode` from ``randomness`` with the seeded generator ``rng``."""
    return Episode(
        strut_pose=sample_strut_pose(rng, parameters.scene, randomness.placement),
        arm_dynamics=sample_arm_dynamics(rng, randomness.manipulator),
        contact_stiffness=sample_contact_stiffness(rng, parameters.contact),
    )


@dataclass(frozen=True, eq=False)
class WorldState:
    """What flows from primitive to primitive: the actuated joints' positions ``q`` and
    velocities ``v`` (arm rad, rad/s; fingers m, m/s), the ``actuation`` being applied (N·m, N;
    a PI tracker taking over continues it, see ``JointPI.start_bumpless``) and, once grasped,
    the strut's pose X_TS in the tool frame (``payload``)."""

    q: np.ndarray
    v: np.ndarray
    actuation: np.ndarray
    payload: RigidTransform | None = None


@dataclass(frozen=True)
class MoveParameters:
    """e1: the motion window is the plan's duration plus ``settle_time`` (s); spec ``eps1`` (m).

    The default eps1 sits in the PD's gravity-error distribution: over 300 episodes of the
    default randomness the move from home to the pre-grasp pose left the PD 15.6 ± 2.5 mm from
    its set point (P(< 19 mm) = 0.88) and the PI below 0.15 mm.
    """

    settle_time: float = 0.5
    eps1: float = 0.019


@dataclass(frozen=True, eq=False)
class MoveResult:
    """e1's outcome: ``position_error`` (m) of the palm w.r.t. the set point at the window's end.

    ``simulated_time`` (s): how far the simulation got, the whole window unless a fault stopped it.
    """

    success: bool
    position_error: float
    state: WorldState
    fault: str | None = None
    simulated_time: float = 0.0
    wall_time: float = 0.0


@dataclass(frozen=True)
class GraspParameters:
    """e2/e5: press the palm on the strut's top with ``desired_force`` F_des (N).

    The nominal palm path is a straight line from where the palm is to the estimated contact
    point pushed F_des / ``preload_stiffness`` further along the approach axis (the depth that
    gives F_des against that stiffness; None: the station's nominal contact stiffness,
    ``math.inf``: no preload),
    taking ``approach_time`` (s); the reference then holds for ``hold_time`` (s) while the
    fingers close, in ``finger_close_time`` (s), to ``finger_clearance`` (m) from the strut.
    The spec compares the mean contact force over the last ``measure_time`` (s) of the window
    with F_des: |error| < ``eps2`` (the force's component along the approach axis).

    The default eps2 was calibrated on the Monte Carlo of the grasps with an accurate and an
    inaccurate pose (stereo's and the prior's), so that the MSD admittances order differently
    with the two; the reliabilities it gives are measured in ``docs/results.md``.
    """

    desired_force: float = 10.0
    preload_stiffness: float | None = None
    approach_time: float = 1.0
    hold_time: float = 1.3
    measure_time: float = 0.5
    finger_close_time: float = 0.3
    finger_clearance: float = 0.002
    eps2: float = 0.6


@dataclass(frozen=True, eq=False)
class GraspResult:
    """e2/e5's outcome: ``force_error`` = mean force - F_des (N) over the measuring window.

    ``mean_force`` is the true contact force's component against the approach axis (N, the
    force the pad presses the strut with along it: what F_des prescribes), ``measured_force``
    the wrist sensor's reading of the same component at the window's end. ``simulated_time``
    (s): how far the simulation got, the whole window unless a fault stopped it.
    """

    success: bool
    force_error: float
    mean_force: float
    measured_force: float
    state: WorldState
    fault: str | None = None
    simulated_time: float = 0.0
    wall_time: float = 0.0
