"""Number of threads of the compiled (numba) kernels.

The compiled kernels spread large batches over numba's threads (runs of worlds per task;
the results are bit-identical whatever the count): the kinematic ground's step
(:data:`~uavugv_env.sim.kinematic_ground.PARALLEL_MIN_WORLDS` worlds and up), the fused
sensing pass (:data:`~uavugv_env.envs.core.PARALLEL_MIN_WORLDS`), the batched noise
(:data:`~uavugv_env.sim.batch.PARALLEL_MIN_WORLDS`), the localization filter and the
generic sensing kernels (:data:`~uavugv_env.sim.kernels.PARALLEL_MIN_WORLDS`). The count
is, in order of precedence:

- :func:`set_num_threads` (process-wide; it applies to every Python thread);
- the environment variable ``UAVUGV_NUM_THREADS`` (an int >= 1, read at the first
  compiled step);
- 1 (serial; no thread pool is started).

The default is one thread because threads only pay on cores of one's own: on a shared,
loaded machine (2 cores, 7 busy processes) two threads made a 4096-world step 2-3x
*slower* than one (the pool's barrier waits for a descheduled worker), while on idle
cores the kernel scales with the count. At most numba's pool size (``NUMBA_NUM_THREADS``,
by default the number of cores) can be used.
"""

from __future__ import annotations

import os

__all__ = ["ENV_VAR", "apply_to_numba", "get_num_threads", "set_num_threads"]

#: Environment variable read at the first compiled step.
ENV_VAR = "UAVUGV_NUM_THREADS"

_requested: int | None = None  # set_num_threads
_from_env: int | None = None  # UAVUGV_NUM_THREADS, once read (0: unset)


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
    kernels, in every Python thread; raises ``ValueError`` otherwise. It overrides
    ``UAVUGV_NUM_THREADS``."""
    global _requested
    _requested = _check(n, "n")


def get_num_threads() -> int:
    """The number of threads the compiled kernels use (module docstring)."""
    global _from_env
    if _requested is not None:
        return _requested
    if _from_env is None:
        raw = os.environ.get(ENV_VAR, "").strip()
        if not raw:
            _from_env = 0
        else:
            try:
                n = int(raw)
            except ValueError:
                raise ValueError(
                    f"{ENV_VAR}={raw!r} must be an int in [1, {_pool_size()}]"
                ) from None
            _from_env = _check(n, ENV_VAR)
    return _from_env or 1


def apply_to_numba() -> int:
    """Set numba's thread count for the calling thread (numba keeps one per thread) to
    :func:`get_num_threads`, before a parallel kernel runs; returns the count."""
    import numba

    n = get_num_threads()
    if numba.get_num_threads() != n:
        numba.set_num_threads(n)
    return n


def _reset() -> None:
    """Forget :func:`set_num_threads` and the environment variable (tests)."""
    global _requested, _from_env
    _requested = _from_env = None
