"""The substeps of one pymunk ground world in one compiled call.

:meth:`~uavugv_env.sim.ground.GroundWorld._physics` steps a space ``substeps`` times a
control period; each substep writes every body's velocity (the drive law of the control
bodies, :func:`~uavugv_env.sim.ground._drive_py`), steps the space and reads every body
back. :func:`substeps` makes the same native calls with the same data, from compiled
code: chipmunk's ``cpSpaceEachBody`` with pymunk.batch's set and get iterators and their
``pmBatchedData`` records, and ``cpSpaceStep``, through their addresses (numba calls a C
function pointer given as an integer), setting the buffers' counts (``num``, the first
``int`` of a ``pmFloatArray`` / ``pmIntArray``) as pymunk.batch's Python calls do. The
compiled code holds the GIL through every substep (cffi's ``cpSpaceStep`` released it
during each step); the collision callbacks, which take it, run as before. The same bits
as the Python loop, which the tests compare.
"""

from __future__ import annotations

from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from ._generator_kernels import _VP, emit_c_call
from .ground import _drive

__all__ = ["substeps"]


@intrinsic
def _call_each(typingctx, fn, space, func, data):
    """``fn(space, func, data)`` for ``void (*)(void *, void *, void *)``."""

    def codegen(context, builder, signature, args):
        return emit_c_call(context, builder, None, [_VP, _VP, _VP], args)

    return types.void(types.uintp, types.uintp, types.uintp, types.uintp), codegen


@intrinsic
def _call_step(typingctx, fn, space, dt):
    """``fn(space, dt)`` for ``void (*)(void *, double)`` (``cpSpaceStep``)."""

    def codegen(context, builder, signature, args):
        return emit_c_call(context, builder, None, [_VP, ir.DoubleType()], args)

    return types.void(types.uintp, types.uintp, types.float64), codegen


@njit(cache=True)
def substeps(addr, put_count, get_count, get_int_count, n_sub, dt, state, body_rows,
             control_rows, u, lead, offset_b, half_base, inv_r, w_max, out):  # fmt: skip
    """Read every body into ``state``, then ``n_sub`` times: the drive law into ``out``,
    write the bodies' velocities, step the space by ``dt``, read the bodies back.

    ``addr`` (7,) uintp: ``cpSpaceEachBody``, ``cpSpaceStep``, the ``cpSpace *``, the
    get iterator and its data, the set iterator and its data. ``put_count``,
    ``get_count``, ``get_int_count``: int32 views of the set buffer's and the get
    buffer's float and int array records (element 0 their ``num``). ``state`` and
    ``out`` are the get and set buffers' memory; the drive law's arguments as
    :func:`~uavugv_env.sim.ground._drive_py`."""
    each, step, cp = addr[0], addr[1], addr[2]
    get_fn, get_data, set_fn, set_data = addr[3], addr[4], addr[5], addr[6]
    get_count[0] = 0
    get_int_count[0] = 0
    _call_each(each, cp, get_fn, get_data)
    filled = put_count[0]
    for _ in range(n_sub):
        _drive(state, body_rows, control_rows, u, lead, offset_b, half_base, inv_r, w_max, out)
        put_count[0] = 0  # (the set iterator reads from the record's start)
        _call_each(each, cp, set_fn, set_data)
        put_count[0] = filled
        _call_step(step, cp, dt)
        get_count[0] = 0
        get_int_count[0] = 0
        _call_each(each, cp, get_fn, get_data)
