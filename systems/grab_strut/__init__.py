"""The first case study: Grab-Strut, a PUMA 560 arm that localises a strut with stereo and grasps
it, in Drake (docs/drake-station.md).

Where each piece lives (a third case study copies this folder's shape and touches nothing
shared; start with ``case_study.py`` and ``primitive_specs.py``):

- ``puma560.py``: the arm's model (kinematics, dynamics, its per-episode fluctuations);
- ``scene.py``: the table, the strut, the gripper and the rough prior on the strut's pose;
- ``contact.py``: the pad–strut spring–damper contact and the wrist force sensor (LeafSystems);
- ``controllers.py``: the joint trackers (PD, PI), the trajectory source and the PAC admittance
  (LeafSystems);
- ``planner.py``: Paul's straight-line planner (e4);
- ``stereo.py``: the stereo rig and the localisation algorithms M0, M1 (e3);
- ``station_parameters.py``, ``station.py``: the station's parameters and the station itself,
  the diagrams the primitives simulate;
- ``scenario.py``: every spec and random law (:class:`GrabStrutScenario`);
- ``primitive_specs.py``: each primitive declared once (algorithms, spec, executor);
- ``environment.py``: :class:`DrakeEnvironment`, the ``--env drake`` environment of the
  ``grab-strut-drake`` machine;
- ``primitives.py``: one primitive alone in a fresh episode (the Monte Carlo trial);
- ``replay.py``: one task recorded with Meshcat into an HTML file (``im-drake replay``);
- ``case_study.py``: the declaration :mod:`systems.environment` finds.
"""
