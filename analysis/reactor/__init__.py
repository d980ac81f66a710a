"""The reactor case study's analysis (the CSTR of ``systems.reactor``), through the shared tools
of ``analysis`` (Monte Carlo, agreement and Holm's verdict, bounds, the off-line optimum, Storm):

- ``models.py``: every primitive's model-based reliability from the linearised model (the exact
  Gaussian probability of its spec, the Kalman filter's Riccati and the closed loop's Lyapunov
  covariances, cvxpy's distribution-free bounds), and what the linearisation leaves out;
- ``measure.py``: the Drake Monte Carlo of every case, keyed as the agreement table keys rows,
  and the reliability tables of the off-line optimum and of Storm;
- ``table.py``: the table twin ``reactor-drake-table`` written from a Monte Carlo;
- ``responses.py``: the station's trajectories under each estimator and controller in one
  episode, as the primitives run them (notebook 04, and the Drake side of the shortfall);
- ``shortfall.py``: the rejected regulation rows taken apart by the parts of their spec, model
  against Drake episodes (appended to ``analyze``'s ``agreement.md``).
"""
