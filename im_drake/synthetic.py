"""Machine files of hostile size, generated: the grammars the size limits are tested on (the
machine file's, the design's and the contexts' tests) and benchmarked on
(``benchmarks/bench_size.py``).

Each function returns the TOML text of a valid machine file with one environment state.
"""

from __future__ import annotations


def chain_of_choices(levels: int) -> str:
    """``N_i -> a_i N_i+1 | b_i N_i+1``: ``2**levels`` tasks of ``levels`` events (one algorithm
    each, a0 more reliable and dearer than b0)."""
    events, productions = [], []
    for i in range(levels):
        events.append(
            f"[events.a{i}.algorithms.X]\ncost = 0.1\nreliability = [0.9]\n"
            f"[events.b{i}.algorithms.Y]\ncost = 0.0\nreliability = [0.8]\n"
        )
        tail = f', "N{i + 1}"' if i + 1 < levels else ""
        for event in (f"a{i}", f"b{i}"):
            productions.append(f'  {{ lhs = "N{i}", rhs = ["{event}"{tail}], p = 0.5 }},')
    return (
        '[machine]\nname = "chain"\nrho = 1.0\n'
        + "".join(events)
        + '[grammar]\nstart = "N0"\nproductions = [\n'
        + "\n".join(productions)
        + "\n]\n"
    )


def wide_task(events: int, algorithms: int) -> str:
    """One production of ``events`` events with ``algorithms`` algorithms each."""
    body = "".join(
        f"[events.e{i}.algorithms.A{j}]\ncost = {0.01 * (j % 7):.2f}\n"
        f"reliability = [{0.99 - 0.9 * j / algorithms:.6f}]\n"
        for i in range(events)
        for j in range(algorithms)
    )
    rhs = ", ".join(f'"e{i}"' for i in range(events))
    return (
        '[machine]\nname = "wide"\nrho = 1.0\n'
        + body
        + f'[grammar]\nstart = "S"\nproductions = [ {{ lhs = "S", rhs = [{rhs}], p = 1.0 }} ]\n'
    )


def deep_chain(levels: int) -> str:
    """``N0 -> e1 N1 -> ... -> e1``: one task of ``levels + 1`` occurrences of e1 (2 algorithms)."""
    productions = [f'{{ lhs = "N{i}", rhs = ["e1", "N{i + 1}"], p = 1.0 }}' for i in range(levels)]
    productions.append(f'{{ lhs = "N{levels}", rhs = ["e1"], p = 1.0 }}')
    return (
        '[machine]\nname = "deep"\nrho = 1.0\n'
        "[events.e1.algorithms.A]\ncost = 0.1\nreliability = [0.9]\n"
        "[events.e1.algorithms.B]\ncost = 0.1\nreliability = [0.8]\n"
        '[grammar]\nstart = "N0"\nproductions = [\n' + ",\n".join(productions) + "\n]\n"
    )


def long_task(events: int, context: bool = True) -> str:
    """One production ``S -> s e1 e1 ... e1`` of ``events`` occurrences (two algorithms each);
    with ``context``, every occurrence of e1 depends on the algorithm s ran (a context of two
    values), so that each of them looks back to the start of the task for its value."""
    if events < 2:
        raise ValueError(f"a long task has at least 2 events (s and e1), got {events}")
    declared = (
        '[events.e1.context]\nvalues = { after-A = ["s:A"], after-B = ["s:B"] }\n'
        if context
        else ""
    )
    reliability = "{ after-A = [0.999], after-B = [0.99] }" if context else "[0.999]"
    body = (
        "[events.s.algorithms.A]\ncost = 0.1\nreliability = [0.9]\n"
        "[events.s.algorithms.B]\ncost = 0.0\nreliability = [0.9]\n"
        + declared
        + f"[events.e1.algorithms.A]\ncost = 0.001\nreliability = {reliability}\n"
        "[events.e1.algorithms.B]\ncost = 0.002\nreliability = [0.995]\n"
    )
    rhs = ", ".join(['"s"', *['"e1"'] * (events - 1)])
    return (
        '[machine]\nname = "long"\nrho = 1.0\n'
        + body
        + f'[grammar]\nstart = "S"\nproductions = [ {{ lhs = "S", rhs = [{rhs}], p = 1.0 }} ]\n'
    )


def sensed_chain(levels: int, context: bool = True) -> str:
    """``S -> s N0``, ``N_i -> a_i N_i+1 | b_i N_i+1``, the last ``-> a_i f | b_i f``: ``2**levels``
    tasks, each opened by a sensor ``s`` (two algorithms) and closed by ``f`` (two algorithms);
    with ``context``, f's reliability depends on the algorithm s ran (two values learned apart),
    so that s decides in every task (docs/design.md, "Decisions for what follows")."""
    events = [
        "[events.s.algorithms.A]\ncost = 0.0\nreliability = [0.95]\n"
        "[events.s.algorithms.B]\ncost = 0.0\nreliability = [0.94]\n"
    ]
    declared = '[events.f.context]\nvalues = { after-A = ["s:A"], after-B = ["s:B"] }\n'
    fine = "{ after-A = [0.5], after-B = [0.99] }" if context else "[0.9]"
    events.append(
        (declared if context else "")
        + f"[events.f.algorithms.free]\ncost = 0.0\nreliability = {fine}\n"
        "[events.f.algorithms.paid]\ncost = 0.3\nreliability = [0.99]\n"
    )
    productions = ['  { lhs = "S", rhs = ["s", "N0"], p = 1.0 },']
    for i in range(levels):
        events.append(
            f"[events.a{i}.algorithms.X]\ncost = 0.1\nreliability = [0.9]\n"
            f"[events.a{i}.algorithms.Y]\ncost = 0.0\nreliability = [0.8]\n"
            f"[events.b{i}.algorithms.X]\ncost = 0.0\nreliability = [0.85]\n"
        )
        tail = f'"N{i + 1}"' if i + 1 < levels else '"f"'
        for event in (f"a{i}", f"b{i}"):
            productions.append(f'  {{ lhs = "N{i}", rhs = ["{event}", {tail}], p = 0.5 }},')
    return (
        '[machine]\nname = "sensed-chain"\nrho = 1.0\n'
        + "".join(events)
        + '[grammar]\nstart = "S"\nproductions = [\n'
        + "\n".join(productions)
        + "\n]\n"
    )
