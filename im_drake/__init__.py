"""im_drake: hierarchical reinforcement learning for Intelligent Machines (Lima & Saridis).

The two-level Hierarchical Learning Stochastic Automaton learns, from success/failure feedback
alone, which task (a string of a stochastic regular grammar) and which primitive algorithm for each
event to use. This package is numpy/scipy only: Drake simulations live in ``systems`` and the
model-based analysis in ``analysis``, both of which build on it.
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
