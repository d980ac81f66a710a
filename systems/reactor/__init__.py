"""The second case study: temperature regulation of the Van de Vusse CSTR in Drake.

Where each piece lives (a third case study copies this folder's shape):

- ``plant.py``: the reactor as a Drake ``LeafSystem`` (:class:`VanDeVusseCSTR`) and its model
  equations (:func:`cstr_derivatives`), linearisation and operating point;
- ``sensors.py``: the two temperature sensors (thermocouple, RTD) as one sampled, quantised
  ``LeafSystem`` with a first-order lag;
- ``estimators.py``: moving average, linear Kalman filter (``filterpy.kalman.KalmanFilter``) and
  unscented Kalman filter (``filterpy.kalman.UnscentedKalmanFilter``) as ``LeafSystem``s;
- ``controllers.py``: PI, LQR (Drake's ``LinearQuadraticRegulator``), linear MPC (a cvxpy QP),
  the relay auto-tuner and the heat selector;
- ``scenario.py``: every spec and random law (:class:`ReactorScenario`);
- ``station.py``: the station diagram, built once per (sensors, estimator) and reset per
  episode;
- ``primitive_specs.py``: each primitive declared once (algorithms, spec, executor);
- ``environment.py``: :class:`ReactorEnvironment`, the ``--env drake`` environment of the
  ``reactor-drake`` machine;
- ``primitives.py``: one primitive alone in a fresh episode (the Monte Carlo trial).
"""
