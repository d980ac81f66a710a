"""Probabilistic model checking of a machine's decision structure with Storm: the public names.

The work is split by what it needs:

- :mod:`im_drake.learned` (the core's): a learned machine's probabilities (:class:`Learned`),
  read from a ``learn`` output (:func:`read_learned`), and its most probable design;
- :mod:`analysis.prism`: the PRISM text, an MDP of the designs (:func:`prism_mdp`) and a DTMC of a
  learned machine (:func:`prism_dtmc`), written by :func:`write_prism` (no stormpy);
- :mod:`analysis.storm`: Storm's checks, the optimum with its scheduler decoded
  (:func:`storm_optimum`) and the learned machine's DTMC (:func:`verify_learned`);
- :mod:`analysis.pareto`: the reliability-cost Pareto front (:func:`pareto_front`) and its plot.

Importing this module imports stormpy; import :mod:`analysis.prism` to write models without it.
"""

from __future__ import annotations

from analysis.pareto import ParetoFront, pareto_front, plot_pareto_front
from analysis.prism import prism_dtmc, prism_mdp, write_prism
from analysis.storm import LearnedVerification, StormOptimum, storm_optimum, verify_learned
from im_drake.learned import Learned, most_probable_design, read_learned

__all__ = [
    "Learned",
    "LearnedVerification",
    "ParetoFront",
    "StormOptimum",
    "most_probable_design",
    "pareto_front",
    "plot_pareto_front",
    "prism_dtmc",
    "prism_mdp",
    "read_learned",
    "storm_optimum",
    "verify_learned",
    "write_prism",
]
