"""Model-based analysis, shared by the case studies (docs/design.md, "Architecture";
docs/analysis.md).

Shared: ``monte_carlo.py`` (Drake Monte Carlo with Wilson intervals), ``agreement.py`` (the
agreement table and Holm's verdict), ``learned_reliability.py`` (a run's learned estimates),
``bounds.py`` (Gaussian probabilities and distribution-free bounds), ``prism.py``,
``storm.py``, ``pareto.py`` and ``model_checking.py`` (model checking), ``verify.py``
(``im-drake verify`` as a library call), ``convergence.py``, ``report.py`` and ``files.py`` (the
notebooks' reports and caches), ``cli.py`` (the commands: start here; ``analyze`` and
``primitive`` dispatch to the machine's case study). Each case study's models and commands are in
its folder: ``grab_strut/``, ``reactor/``.
"""
