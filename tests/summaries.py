"""A learn run's ``summary.json`` made from learned probabilities, for the tests that read one back
(``im_drake.learned.read_learned``, ``verify --learned``)."""

from __future__ import annotations

from im_drake.learned import Learned
from im_drake.machine import Machine


def summary_of(machine: Machine, sets: dict[str, Learned]) -> dict:
    """A summary.json as `learn` writes it: decisions labelled ``e2``, ``e2 [key]`` (context
    keying) or ``e2 @ <task>`` (task keying)."""
    final = {}
    for name, learned in sets.items():
        rows = [
            {
                "level": "organization",
                "decision": p.lhs,
                "alternative": str(p),
                "probability": learned.productions.get(str(p), 1.0),
            }
            for p in machine.grammar.productions
        ]
        for (event, key, algorithm), probability in learned.algorithms.items():
            label = (
                event
                if not key
                else f"{event} @ {key}"
                if learned.keying == "task"
                else (f"{event} [{key}]")
            )
            rows.append(
                {
                    "level": "coordination",
                    "decision": label,
                    "alternative": algorithm,
                    "probability": probability,
                }
            )
        final[name] = rows
    return {"machine": {"name": machine.name}, "final": final}
