"""Grab-Strut's analysis (the arm and strut of ``systems.grab_strut``), through the shared tools
of ``analysis`` (Monte Carlo, agreement and Holm's verdict, bounds, the off-line optimum, Storm).

Where each piece lives (start with ``reliability.py``, which joins the others):

- ``arm_reliability.py``: e1's trackers, their linearised closed loops and the palm error's law;
- ``grasp_reliability.py``: the grasps' steady-state force error and its bounds (e2, e5);
- ``stereo_reliability.py``: the stereo pose error's covariance and e3's reliability;
- ``path_feasibility.py``: e4's planned-path feasibility over the strut placement;
- ``reliability.py``: every case's model prediction (``PREDICTORS``), its Drake Monte Carlo, the
  learned estimates, the off-line optima;
- ``drake_learning.py``: Drake-in-the-loop learning runs with their cache (the notebooks');
- ``analyze.py``, ``primitive.py``: ``im-drake analyze`` and ``im-drake primitive`` for this
  case study (``analysis.cli`` dispatches by the machine's case study).
"""
