"""im_drake: hierarchical reinforcement learning for Intelligent Machines (Lima & Saridis).

The two-level Hierarchical Learning Stochastic Automaton learns, from success/failure feedback
alone, which task (a string of a stochastic regular grammar) and which primitive algorithm for each
event to use. This package is numpy/scipy only: Drake simulations live in ``systems`` and the
model-based analysis in ``analysis``, both of which build on it.

Where to start: :func:`load_machine` reads a machine file (:mod:`im_drake.machine_file`; the
model is :mod:`im_drake.machine`), :class:`ExperimentSettings` and :func:`run_experiment`
(:mod:`im_drake.experiment`) learn on it, :mod:`im_drake.jobs` does what the ``learn``,
``reproduce`` and ``compare`` commands do and returns their reports. Inside, from the bottom up
(docs/design.md, "Architecture", lists every module): the machine as dense arrays and the decision
rule (:mod:`im_drake.hierarchy`), the learning schemes (:mod:`im_drake.schemes`, their KL bounds in
:mod:`im_drake.kl_bounds`), the one learner (:mod:`im_drake.learner`), the off-line optimum
(:mod:`im_drake.design`), the learned machine (:mod:`im_drake.learned`), the worker pool and
checkpoints (:mod:`im_drake.execution`, :mod:`im_drake.checkpoint`), outputs
(:mod:`im_drake.results`, :mod:`im_drake.figures`, :mod:`im_drake.publish`) and the command line
(:mod:`im_drake.cli`, its options in :mod:`im_drake.options`).
"""

from im_drake.environment import Environment, Outcome, TableEnvironment
from im_drake.experiment import ExperimentResult, ExperimentSettings, Schedule, run_experiment
from im_drake.learner import Learner
from im_drake.machine import Machine, MachineError
from im_drake.machine_file import load_machine, parse_machine

__all__ = [
    "Environment",
    "ExperimentResult",
    "ExperimentSettings",
    "Learner",
    "Machine",
    "MachineError",
    "Outcome",
    "Schedule",
    "TableEnvironment",
    "load_machine",
    "parse_machine",
    "run_experiment",
]
