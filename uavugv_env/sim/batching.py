"""The batch protocol's argument checks, one definition for every batched component.

Every batched component (:class:`~uavugv_env.sim.world.World`, the UAV models, the
grounds) takes a batch size B >= 1 and world indices in the same forms:

>>> import numpy as np
>>> as_index(None, 3).tolist(), as_index(np.array([True, False, True]), 3).tolist()
([0, 1, 2], [0, 2])
>>> as_index([2, 0], 3).tolist()
[2, 0]
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["as_index", "check_batch_size"]


def check_batch_size(batch_size) -> int:
    """``batch_size`` as an int >= 1; ``ValueError`` naming it otherwise (bools refused)."""
    if isinstance(batch_size, (bool, np.bool_)) or not isinstance(batch_size, (int, np.integer)):
        raise ValueError(f"batch_size={batch_size!r} must be an int >= 1")
    if batch_size < 1:
        raise ValueError(f"batch_size={batch_size!r} must be an int >= 1")
    return int(batch_size)


@njit(cache=True)
def _increasing_in_range(idx, batch) -> bool:
    """Every entry of the int64 array ``idx`` in [0, ``batch``) and each larger than the
    one before (so distinct)."""
    for j in range(idx.shape[0]):
        v = idx[j]
        if v < 0 or v >= batch or (j > 0 and v <= idx[j - 1]):
            return False
    return True


def as_index(index, batch: int) -> np.ndarray:
    """World indices (k,) int64 from ``index``: None (every world), a bool mask of length
    B, or a 1-D array of distinct ints in [0, B); ``ValueError`` otherwise. The result is
    a new array."""
    if index is None:
        return np.arange(batch, dtype=np.int64)
    if (
        type(index) is np.ndarray
        and index.dtype == np.int64
        and index.ndim == 1
        and _increasing_in_range(index, batch)
    ):  # the usual case, one compiled pass (anything else: the checks below)
        return index.copy()
    idx = np.asarray(index)
    if idx.dtype == np.bool_:
        if idx.shape != (batch,):
            raise ValueError(f"index is a bool mask of shape {idx.shape}; expected ({batch},)")
        return np.flatnonzero(idx).astype(np.int64)
    if idx.ndim != 1 or (idx.size and not np.issubdtype(idx.dtype, np.integer)):
        raise ValueError(
            f"index={index!r} must be a 1-D int array or a bool mask of length {batch}"
        )
    idx = idx.astype(np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= batch):
        raise ValueError(f"index has entries outside [0, {batch}): {idx.tolist()}")
    # (strictly increasing indices, the usual case, are distinct without a sort)
    if idx.size > 1 and not (idx[1:] > idx[:-1]).all() and np.unique(idx).size != idx.size:
        raise ValueError(f"index repeats a world: {idx.tolist()}")
    return idx
