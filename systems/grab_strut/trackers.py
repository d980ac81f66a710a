"""e1's joint trackers, by algorithm name: the registry :data:`TRACKERS` that the station builds
its diagrams from, the Drake machine's e1 algorithms come from, and the model-based analysis reads
each tracker's linear law from.

A new tracker takes its LeafSystem (in :mod:`systems.grab_strut.controllers`: ports
``estimated_state`` and ``desired_state`` in, ``get_actuation_output_port()`` out, and
``start_bumpless``), one :class:`Tracker` line here, and its algorithm in the machine file
(docs/design.md, "Extending the Drake case study").
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from pydrake.systems.framework import Context, InputPort, OutputPort

from systems.grab_strut.controllers import JointPD, JointPI
from systems.grab_strut.station_parameters import StationParameters


class JointTracker(Protocol):
    """A joint controller the station's primitives can use (e1's trackers, the grasps' inner
    loop, or a user's own LeafSystem): input ports ``estimated_state`` and ``desired_state``
    (2 n: q then v of the n actuated joints, rad, m, rad/s, m/s), an actuation output
    (n: N·m, N) and a bumpless start."""

    def GetInputPort(self, name: str) -> InputPort: ...

    def get_actuation_output_port(self) -> OutputPort:
        """The actuation (N·m, N) the station's ``actuation`` input takes."""
        ...

    def start_bumpless(self, context: Context, actuation: np.ndarray) -> None:
        """Set the controller's state (in its ``context``, inputs connected) so that its output
        continues ``actuation``, the last applied one, when a primitive starts."""
        ...


@dataclass(frozen=True)
class LinearLaw:
    """A tracker's law on the six arm joints, u = Kp e + Kd ė (+ Ki ∫e): what the analysis
    linearises (:mod:`analysis.grab_strut.arm_reliability`). ``ki`` None: no integral action,
    the tracker settles to a static gravity error."""

    kp: np.ndarray
    kd: np.ndarray
    ki: np.ndarray | None = None


@dataclass(frozen=True)
class Tracker:
    """One e1 algorithm: its LeafSystem (``make``) and its linear law (``law``), both from the
    station's parameters (its gains)."""

    name: str
    make: Callable[[StationParameters], JointTracker]
    law: Callable[[StationParameters], LinearLaw]


def _pd_law(parameters: StationParameters) -> LinearLaw:
    gains = parameters.pd_gains
    return LinearLaw(np.array(gains.kp[:6]), np.array(gains.kd[:6]))


def _pi_law(parameters: StationParameters) -> LinearLaw:
    gains = parameters.pi_gains
    return LinearLaw(np.array(gains.kp[:6]), np.array(gains.kd[:6]), np.array(gains.ki[:6]))


TRACKERS: Mapping[str, Tracker] = {
    tracker.name: tracker
    for tracker in (
        Tracker("PD", lambda parameters: JointPD(parameters.pd_gains), _pd_law),
        Tracker("PI", lambda parameters: JointPI(parameters.pi_gains), _pi_law),
    )
}
"""e1's trackers by algorithm name (a new one adds its line here)."""

GRASP_TRACKER = "PI"
"""The tracker of the grasps: e5's position grasp and the PAC's inner loop."""


def tracker(name: str) -> Tracker:
    """The tracker ``name`` (ValueError naming the known ones)."""
    if name not in TRACKERS:
        raise ValueError(f"unknown tracker {name!r}; expected one of {', '.join(TRACKERS)}")
    return TRACKERS[name]
