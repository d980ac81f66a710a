"""The Drake environment plugin of the HLSA, shared by every case study: ``--env drake`` builds
the environment of the case study whose primitives the machine's events are.

The case studies are a registry found on disk (:func:`case_studies`): every package
``systems/<package>/`` with a module ``case_study.py`` defining ``CASE_STUDY``
(:class:`systems.case_study.CaseStudy`). :func:`case_study_of` picks one by the machine,
:func:`make_drake_environment` builds its environment and :func:`load_any_scenario` reads a
scenario file for the case study whose fields it names. The ``im_drake.environments`` entry
point ``drake`` is :data:`make_drake_environment`, an
:class:`im_drake.environment.EnvironmentPlugin`.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import importlib.util
import pkgutil
from pathlib import Path

import systems
from im_drake.environment import Environment, EnvironmentPlugin
from im_drake.machine import Machine, MachineError
from systems.case_study import CaseStudy
from systems.scenario_files import read_overrides


@functools.cache
def case_studies() -> tuple[CaseStudy, ...]:
    """Every case study of ``systems`` (its packages with a ``case_study`` module), by package
    name: a new one is found without an edit here."""
    found = []
    for package in sorted(pkgutil.iter_modules(systems.__path__), key=lambda p: p.name):
        if not package.ispkg:
            continue
        if importlib.util.find_spec(f"systems.{package.name}.case_study") is None:
            continue
        module = importlib.import_module(f"systems.{package.name}.case_study")
        found.append(module.CASE_STUDY)
    return tuple(found)


def case_study_of(machine: Machine) -> CaseStudy:
    """The case study that simulates every event of ``machine`` (by event id); when none does,
    the one sharing the most events (its environment then names what it lacks)."""
    events = {event.id for event in machine.events}
    return max(case_studies(), key=lambda study: len(events & study.primitives.keys()))


def drake_environment(machine: Machine, scenario: object | None = None) -> Environment:
    """The environment of ``--env drake``: the machine's case study's (:func:`case_study_of`),
    with its default scenario or the one ``--scenario FILE`` gave (:func:`load_any_scenario`)."""
    study = case_study_of(machine)
    if scenario is not None and not isinstance(scenario, study.scenario):
        raise MachineError(
            f"--scenario: the file is a {type(scenario).__name__} scenario, but the machine "
            f"{machine.name!r} is a {study.name} machine: give a {study.scenario.__name__} file"
        )
    return study.environment(machine, scenario)


def load_any_scenario(path: str | Path) -> object:
    """The scenario of the file ``path``, read by the case study whose scenario has every
    top-level table and key of the file; when none has, by the one sharing the most (Grab-Strut's
    on a tie), so that its error names the unknown field."""
    document = read_overrides(path)
    studies = case_studies()

    def shared(study: CaseStudy) -> int:
        return len(document.keys() & {f.name for f in dataclasses.fields(study.scenario)})

    for study in studies:
        if document.keys() <= {f.name for f in dataclasses.fields(study.scenario)}:
            return study.load_scenario(path)
    return max(studies, key=shared).load_scenario(path)


make_drake_environment = EnvironmentPlugin("drake", drake_environment, load_any_scenario)
"""The ``im_drake.environments`` entry point ``drake``: called with a machine (and optionally a
scenario), the environment of :func:`drake_environment`."""
