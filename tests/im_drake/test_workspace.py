"""Work buffers (im_drake.workspace): one buffer per (name, shape, dtype), handed out again on
every call."""

from __future__ import annotations

import numpy as np

from im_drake.workspace import Workspace


def test_the_same_name_shape_and_dtype_give_the_same_buffer() -> None:
    workspace = Workspace()
    first = workspace("j", (3, 4))
    first[:] = 7.0
    again = workspace("j", [3, 4])  # a list of the same shape is the same key
    assert again is first and (again == 7.0).all() and first.dtype == np.float64


def test_another_name_shape_or_dtype_gives_another_buffer() -> None:
    workspace = Workspace()
    first = workspace("j", (3, 4))
    others = [workspace("k", (3, 4)), workspace("j", (4, 3)), workspace("j", (3, 4), np.int64)]
    assert all(other is not first for other in others)
    assert [o.shape for o in others] == [(3, 4), (4, 3), (3, 4)]
    assert others[2].dtype == np.int64 and len({id(o) for o in others}) == 3
