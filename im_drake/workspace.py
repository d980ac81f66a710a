"""Work arrays kept from one iteration to the next, so that the engine does not lean on the
allocator.

An iteration of the batched learners makes the same temporaries every time: a J per (automaton,
slot, run), the Newton iterates of the KL bounds, the designs' products. Allocated afresh, arrays
of more than the C library's mmap threshold (128 KiB by default) are mapped and unmapped every
iteration; with ``MALLOC_TRIM_THRESHOLD_`` set, as a Dask nanny starts its workers
(``distributed.nanny.pre-spawn-environ``), that threshold no longer adapts and each such array
costs fresh pages and their faults: KL-UCB ran 2.9x slower so. A :class:`Workspace` hands out the
same buffer for the same name and shape every iteration (docs/design.md, "Speed").
"""

from __future__ import annotations

import numpy as np


class Workspace:
    """Named buffers, each allocated once per (name, shape, dtype), then re-used."""

    def __init__(self) -> None:
        self._buffers: dict[tuple, np.ndarray] = {}

    def __call__(self, name: str, shape: tuple[int, ...], dtype: type = float) -> np.ndarray:
        """The buffer ``name`` of ``shape`` and ``dtype`` (its contents are whatever the last
        user left: write before reading)."""
        key = (name, tuple(shape), np.dtype(dtype).str)
        buffer = self._buffers.get(key)
        if buffer is None:
            buffer = self._buffers[key] = np.empty(shape, dtype)
        return buffer
