"""Number of threads of the compiled (numba) kernels.

The compiled step of :class:`~uavugv_env.sim.kinematic_ground.BatchKinematicGround`
spreads large batches over numba's threads (one world per task; results are
bit-identical whatever the count). The count is, in order of precedence:

- :func:`set_num_threads` (for the calling thread, as ``numba.set_num_threads``);
- the environment variable ``UAVUGV_NUM_THREADS`` (an int >= 1, read at the first
  compiled step; at most numba's pool size);
- numba's default: ``NUMBA_NUM_THREADS``, i.e. the number of CPU cores.

With one thread the kernels run serially (no thread pool is started). The pool size
itself is numba's ``NUMBA_NUM_THREADS`` (set before the first parallel call).
"""

from __future__ import annotations

import os

__all__ = ["ENV_VAR", "get_num_threads", "set_num_threads"]

#: Environment variable read at the first compiled step.
ENV_VAR = "UAVUGV_NUM_THREADS"

_env_checked = False


def _pool_size() -> int:
    import numba

    return int(numba.config.NUMBA_NUM_THREADS)


def _check(n, name: str) -> int:
    limit = _pool_size()
    if isinstance(n, bool) or not isinstance(n, int):
        raise ValueError(f"{name}={n!r} must be an int in [1, {limit}]")
    if not 1 <= n <= limit:
        raise ValueError(
            f"{name}={n!r} must be in [1, {limit}] (numba's pool size NUMBA_NUM_THREADS)"
        )
    return n


def set_num_threads(n: int) -> None:
    """Use ``n`` threads (1 <= n <= numba's ``NUMBA_NUM_THREADS``) for the compiled
    kernels called from this thread; raises ``ValueError`` otherwise."""
    import numba

    global _env_checked
    numba.set_num_threads(_check(n, "n"))
    _env_checked = True  # an explicit choice wins over the environment variable


def get_num_threads() -> int:
    """The number of threads the compiled kernels use (called from this thread)."""
    import numba

    apply_env()
    return int(numba.get_num_threads())


def apply_env() -> None:
    """Apply ``UAVUGV_NUM_THREADS`` once (no-op when unset or already applied)."""
    global _env_checked
    if _env_checked:
        return
    raw = os.environ.get(ENV_VAR)
    if raw is None or raw.strip() == "":
        _env_checked = True
        return
    try:
        n = int(raw)
    except ValueError:
        raise ValueError(f"{ENV_VAR}={raw!r} must be an int in [1, {_pool_size()}]") from None
    import numba

    numba.set_num_threads(_check(n, ENV_VAR))
    _env_checked = True
