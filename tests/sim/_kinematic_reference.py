"""The kinematic ground step in numpy: the readable reference of the compiled kernel.

:class:`ReferenceKinematicGround` is a :class:`~uavugv_env.sim.kinematic_ground.BatchKinematicGround`
(same state, reset and outputs) with :meth:`~ReferenceKinematicGround.step_reference`, the
model of the ``kinematic_ground`` module docstring written in numpy: complex numbers
``x + i y`` for positions and headings, whole-batch array operations. It is the oracle of
``tests/sim/test_ground_kernels.py`` (the compiled step agrees to rounding on contact-free
motion and to ~1e-12 with contacts, with the same contact counts) and the "numpy" column
of ``benchmarks/ground_kernels.py``; ``copy.deepcopy`` of one steps with either method.

Element-wise work over every robot runs in blocks of about :data:`BLOCK_ROBOTS` robots
(temporaries stay small and in cache); the saturated robots and the worlds the broad phase
flags are gathered once over the whole batch into compact arrays, processed, and scattered
back.
"""

from __future__ import annotations

import numpy as np

from uavugv_env.sim.ground import check_batch_command
from uavugv_env.sim.kinematic_ground import MAX_PROJECTION_ITERATIONS, BatchKinematicGround

#: Worlds are stepped in blocks of about this many robots (arrays of 64 KiB).
BLOCK_ROBOTS = 4096
_PROJECTION_TOL_M = 1e-9
_TINY = 1e-300


def _expi_taylor(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(exp(i a), sin(a)/a)`` by Taylor series; exact to rounding for ``|a| <= 0.05``."""
    a2 = a * a
    cos = 1.0 - a2 * 0.5 * (1.0 - a2 * (1.0 / 12.0) * (1.0 - a2 * (1.0 / 30.0)))
    sinc = 1.0 - a2 * (1.0 / 6.0) * (1.0 - a2 * (1.0 / 20.0) * (1.0 - a2 * (1.0 / 42.0)))
    return cos + 1j * (a * sinc), sinc


#: a² coefficients of the nested Taylor series in :func:`_expi_taylor`, innermost last:
#: rows (cos, sinc) × (outer, middle, inner), shape (6, 1).
_TAYLOR_COEFFICIENTS = np.array(
    [[0.5], [1.0 / 6.0], [1.0 / 12.0], [1.0 / 20.0], [1.0 / 30.0], [1.0 / 42.0]]
)


def _expi_exact(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.cos(a) + 1j * np.sin(a), np.sinc(a / np.pi)


#: Largest matrix (entries) given to one BLAS matrix-vector product: OpenBLAS runs these
#: single-threaded below 9216 entries, and waking its threads costs far more than the
#: product (on a loaded machine, more than a whole step).
_BLAS_CHUNK = 8192


def _one_plus_cos(s: np.ndarray, re: np.ndarray, im: np.ndarray) -> np.ndarray:
    """``|ζ| + Re ζ`` (``s = |ζ|``), as ``(Im ζ)² / (|ζ| - Re ζ)`` where ``Re ζ < 0``.

    The two are equal; the second has no cancellation when ζ points backwards, where the
    plain sum loses all its digits (the heading of a robot commanded to reverse)."""
    a = s + re
    neg = re < 0.0
    if neg.any():
        a[neg] = (im[neg] * im[neg]) / (s[neg] - re[neg])
    return a


def _row_count(mask: np.ndarray) -> np.ndarray:
    """Number of true entries per leading index (S,) as float64; through a matmul, which
    is far faster than numpy's reductions over short trailing axes (in row chunks that
    keep BLAS single-threaded, see :data:`_BLAS_CHUNK`)."""
    m = mask.reshape(mask.shape[0], -1).astype(np.float64)
    ones = np.ones(m.shape[1])
    if m.size <= _BLAS_CHUNK:
        return m @ ones
    rows = max(1, _BLAS_CHUNK // m.shape[1])
    return np.concatenate([m[i : i + rows] @ ones for i in range(0, m.shape[0], rows)])


def _parts(c: np.ndarray) -> np.ndarray:
    """A C-contiguous complex array (...) as its float64 (re, im) parts (..., 2), a view."""
    return c.view(np.float64).reshape(c.shape + (2,))


def _unit(D: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """``D / |D|`` (``dist = |D|``, D C-contiguous), +1 where ``|D| <= 1e-12``.

    The same rounding as ``D / np.maximum(dist, 1e-12)``: numpy divides a complex by a
    real as a product with the reciprocal, done here on the real parts (no casts)."""
    recip = np.maximum(dist, 1e-12)
    np.divide(1.0, recip, out=recip)
    out = np.multiply(D, recip)
    small = dist <= 1e-12
    if small.any():
        out[small] = 1.0
    return out


def _length(D: np.ndarray) -> np.ndarray:
    """``|D|`` of a complex array as ``sqrt(re² + im²)``, the floating-point operations
    of the kernel's ``_norm`` (the same bits for the same D).

    Every contact gap is measured with it, never with numpy's complex ``abs``: that is a
    differently rounded ``hypot`` (an ulp apart), so at a pair left exactly touching the
    two implementations would put the gap on opposite sides of 0 and disagree on the
    overlap (a contact begin in one only)."""
    out = D.real * D.real
    out += D.imag * D.imag
    return np.sqrt(out, out=out)


def _sum_last(x: np.ndarray) -> np.ndarray:
    """Sum over the last axis (through a matmul, see :func:`_row_count`)."""
    return x @ np.ones(x.shape[-1], dtype=x.dtype)


class ReferenceKinematicGround(BatchKinematicGround):
    """:class:`BatchKinematicGround` with the numpy step :meth:`step_reference`."""

    def __init__(self, config, batch_size: int) -> None:
        super().__init__(config, batch_size)
        self._expi = _expi_taylor if self._ip[2] else _expi_exact
        iu, ju = self._pair_i, self._pair_j
        self._npairs = n_pairs = iu.size
        # pushes: robot k's N - 1 pair terms in pair order (the order of the product with
        # the signed pair-incidence matrix), as columns of [+h, -h] (+ as j, - as i)
        n = self.n
        terms = np.empty((max(n - 1, 0), n), dtype=np.intp)
        for k in range(n):
            col = [p if ju[p] == k else n_pairs + p for p in range(n_pairs) if k in (iu[p], ju[p])]
            terms[:, k] = col
        self._push_terms = terms

    # --- kinematics -----------------------------------------------------------------
    def _advance(self, P, z, U, s, sat, omega, substeps: int):
        """Motion over ``substeps`` physics steps without contacts; new (P, z) arrays."""
        P1, z1 = self._advance_free(P, z, U, s, substeps * self.dt_physics)
        if sat.any():
            i = np.flatnonzero(sat)
            Ps, zs = self._midpoint_substeps(
                P.ravel()[i], z.ravel()[i], U.ravel()[i], omega.ravel()[i], substeps
            )
            P1.ravel()[i] = Ps
            z1.ravel()[i] = zs
        return P1, z1

    def _advance_free(self, P, z, U, s, duration: float):
        """The exact closed loop over ``duration`` (valid for unsaturated commands)."""
        b = self._b
        # tan(ψ/2) ← tan(ψ/2)·exp(-|u| t / b), p_B ← p_B + u t. Plain form:
        #   ζ = conj(z) U (= |u| e^{iψ} = v + i b ω),  a = |u| + Re ζ,  β = Im ζ
        #   (a as β² / (|u| - Re ζ) where Re ζ < 0: no cancellation near ψ = π),
        #   q = exp(-|u| t / b),  g = (a² + q β²) + i (a β)(1 - q)  (∝ e^{i(ψ - ψ')/2}),
        #   rot = (g² + tiny) / (|g|² + tiny),  z' = z rot,  P' = P + b (z - z') + U t;
        # evaluated with the same roundings on the real parts (no complex-real casts) for
        # large arrays, as written for small ones (fewer calls).
        if z.size < 1024:
            zeta = z.conjugate() * U
            a = _one_plus_cos(s, zeta.real, zeta.imag)
            bb = zeta.imag
            q = np.exp(s * (-duration / b))
            g = (a * a + q * (bb * bb)) + 1j * ((a * bb) * (1.0 - q))
            rot = (g * g + _TINY) / (g.real * g.real + g.imag * g.imag + _TINY)
            z1 = z * rot
            return P + b * (z - z1) + U * duration, z1
        zeta = z.conjugate() * U
        a = _one_plus_cos(s, zeta.real, zeta.imag)
        bb = zeta.imag
        q = s * (-duration / b)
        np.exp(q, out=q)
        g = np.empty(z.shape, dtype=complex)
        gp = _parts(g)
        t = a * a
        u2 = bb * bb
        u2 *= q
        np.add(t, u2, out=gp[..., 0])
        np.multiply(a, bb, out=t)
        np.subtract(1.0, q, out=q)
        np.multiply(t, q, out=gp[..., 1])
        rot = g * g
        rp = _parts(rot)
        rp[..., 0] += _TINY
        den = np.multiply(gp[..., 0], gp[..., 0], out=t)
        np.multiply(gp[..., 1], gp[..., 1], out=u2)
        den += u2
        den += _TINY
        np.divide(1.0, den, out=den)  # complex / real is a product with the reciprocal
        rot *= den
        z1 = z * rot
        P1 = z - z1
        P1 *= b
        P1 += P
        P1 += U * duration
        return P1, z1

    def _limit(self, w: np.ndarray) -> np.ndarray:
        """Common factor that brings ``w = v + i b ω`` inside the wheel-speed limit."""
        mag = np.abs(_parts(np.ascontiguousarray(w)))  # |v|, |b ω|
        peak = mag[..., 1] * self._c
        peak += mag[..., 0]
        np.maximum(peak, self._v_top, out=peak)
        return np.divide(self._v_top, peak, out=peak)

    def _midpoint_substeps(self, P, z, U, omega, substeps: int):
        """Commands beyond ``max_point_speed_mps`` (1-D arrays): per substep, the limited
        law at the heading predicted for the middle of the substep from the previous
        substep's turn rate (``omega`` before the first), then an exact arc.

        The same floating-point operations as the plain form (``w = conj(z rot) U``,
        ``w *= limit(w)``, ``rot, sinc = expi(Im w dt / 2b)``, ``P += Re w dt sinc z rot``,
        ``z = z rot²``), fused into preallocated buffers: ``w`` is kept as its conjugate
        ``z rot conj(U)`` and the two Taylor series are evaluated side by side.
        """
        half = 0.5 * self.dt_physics
        dt = self.dt_physics
        if self._expi is not _expi_taylor:
            return self._midpoint_substeps_plain(P, z, U, omega, substeps)
        m = P.size
        P = np.array(P, dtype=complex)  # private copies, updated in place
        z = np.array(z, dtype=complex)
        Uc = U.conjugate()
        rot = np.empty(m, dtype=complex)
        rotv = rot.view(np.float64).reshape(m, 2)
        q = np.empty(m, dtype=complex)  # conj(w), w = v + i b ω
        qv = q.view(np.float64).reshape(m, 2)
        zm = np.empty(m, dtype=complex)
        absq = np.empty((m, 2))
        peak = np.empty(m)
        a = np.empty(m)
        a2 = np.empty(m)
        series = np.empty((6, m))  # a² times the coefficients of cos (even rows), sinc (odd)
        acc = np.empty((2, m))  # (cos, sinc)
        step = np.empty(m, dtype=complex)
        coef = _TAYLOR_COEFFICIENTS
        c, v_top, k_rot = self._c, self._v_top, -half / self._b

        def expi() -> None:  # rot, acc[1] = exp(i a), sin(a)/a as _expi_taylor (same order)
            np.multiply(a, a, out=a2)
            np.multiply(coef, a2, out=series)
            np.subtract(1.0, series[4:6], out=acc)
            np.multiply(series[2:4], acc, out=acc)
            np.subtract(1.0, acc, out=acc)
            np.multiply(series[0:2], acc, out=acc)
            np.subtract(1.0, acc, out=acc)
            rotv[:, 0] = acc[0]
            np.multiply(a, acc[1], out=rotv[:, 1])

        np.multiply(omega, half, out=a)
        expi()
        for _ in range(substeps):
            np.multiply(z, rot, out=zm)  # predicted mid-substep heading
            np.multiply(zm, Uc, out=q)  # conj(v + i b ω)
            np.abs(qv, out=absq)
            np.multiply(absq[:, 1], c, out=peak)
            np.add(absq[:, 0], peak, out=peak)
            np.maximum(peak, v_top, out=peak)
            np.divide(v_top, peak, out=peak)  # the limit factor
            q *= peak  # a real factor: the same products as w *= limit(w)
            np.multiply(qv[:, 1], k_rot, out=a)  # ω dt / 2 (Im w = -Im q)
            expi()
            np.multiply(z, rot, out=zm)
            np.multiply(acc[1], dt, out=peak)
            np.multiply(qv[:, 0], peak, out=peak)  # travel v dt sinc
            np.multiply(zm, peak, out=step)
            P += step
            np.multiply(zm, rot, out=z)
        return P, z

    def _midpoint_substeps_plain(self, P, z, U, omega, substeps: int):
        """:meth:`_midpoint_substeps` for any ``expi`` (large physics steps)."""
        half = 0.5 * self.dt_physics
        dt = self.dt_physics
        expi = self._expi
        rot, _ = expi(omega * half)
        for _ in range(substeps):
            w = (z * rot).conjugate() * U  # v + i b ω at the predicted mid-substep heading
            w *= self._limit(w)
            rot, sinc = expi(w.imag * (half / self._b))
            zm = z * rot
            P = P + (w.real * (dt * sinc)) * zm
            z = zm * rot
        return P, z

    # --- contacts ---------------------------------------------------------------------
    def _busy(self, P: np.ndarray, sl: slice) -> np.ndarray:
        """(S,) worlds ``sl`` (positions P) where a contact may happen in this step."""
        reach = self._reach
        r = self._r
        n, m = self.n, P.shape[0]
        # robot-major (N, S) layout: every test below runs over long contiguous rows and
        # is reduced over the leading axis (a row-wise OR), never over a short last axis
        PT = np.ascontiguousarray(P.T)
        near = np.abs(PT.view(np.float64)) > self._half - reach  # (N, 2S): x, y per world
        busy = np.logical_or.reduce(near, axis=0).view(np.uint16) != 0  # (S,)
        if self._npairs:  # every pair (i, i + k), grouped by k (the order is irrelevant here)
            D = np.empty((self._npairs, m), dtype=complex)
            row = 0
            for k in range(1, n):
                np.subtract(PT[k:], PT[: n - k], out=D[row : row + n - k])
                row += n - k
            close = np.abs(D) < 2 * r + 2 * reach
            busy |= np.logical_or.reduce(close, axis=0)
        for c, rad in ((self._circ_c, self._circ_r), (self._poly_c, self._poly_rad)):
            if c.shape[1]:
                near = np.abs(P[:, :, None] - c[sl][:, None, :]) < (r + reach + rad[sl])[:, None, :]
                busy |= _row_count(near) > 0
        return busy

    def _detect(self, P: np.ndarray, w: np.ndarray):
        """Gaps (m, negative = overlap) and push directions of every contact pair.

        Returns a list of (gap, direction, kind) for the UGV pairs i < j (S, M) (direction
        from i to j; coincident centres: +x), circles (S, N, Kc) and polygons (S, N, Kp)
        (direction outward), and the wall gaps (S, N, 4). Lengths by :func:`_length`
        (the kernel's bits: the signs of these gaps decide the contacts).
        """
        r = self._r
        out = []
        if self._npairs:
            D = np.empty((P.shape[0], self._npairs), dtype=complex)
            np.subtract(P[:, self._pair_j], P[:, self._pair_i], out=D)  # (S, M): P_j - P_i
            dist = _length(D)
            out.append((dist - 2 * r, _unit(D, dist), None))
        if self._circ_c.shape[1]:
            D = P[:, :, None] - self._circ_c[w][:, None, :]
            dist = _length(D)
            gap = dist - (r + self._circ_r[w][:, None, :])
            out.append((gap, _unit(D, dist), 1))
        kp = self._poly_a.shape[1]
        if kp:
            gaps = np.empty(P.shape + (kp,))
            dirs = np.empty(P.shape + (kp,), dtype=complex)
            for k in range(kp):
                gaps[..., k], dirs[..., k] = self._polygon_distance(P, w, k)
            out.append((gaps - r, dirs, 1))
        x, y = P.real, P.imag
        h = self._half
        walls = np.empty(P.shape + (4,))
        np.subtract(h, x, out=walls[..., 0])
        np.add(x, h, out=walls[..., 1])
        np.subtract(h, y, out=walls[..., 2])
        np.add(y, h, out=walls[..., 3])
        return out, walls

    def _polygon_distance(self, P: np.ndarray, w: np.ndarray, k: int):
        """Signed distance (S, N) to polygon slot k and the outward unit normal."""
        A = self._poly_a[w, k][:, None, :]  # (S, 1, V)
        E = self._poly_e[w, k][:, None, :]
        Nrm = self._poly_n[w, k][:, None, :]
        rel = P[:, :, None] - A  # (S, N, V)
        h = rel.real * Nrm.real + rel.imag * Nrm.imag
        t = np.clip(
            (rel.real * E.real + rel.imag * E.imag) / self._poly_len2[w, k][:, None, :], 0, 1
        )
        gapv = rel - t * E
        seg = _length(gapv)
        i_in = np.argmax(h, axis=2)[..., None]
        h_max = np.take_along_axis(h, i_in, axis=2)[..., 0]
        i_out = np.argmin(seg, axis=2)[..., None]
        d_out = np.take_along_axis(seg, i_out, axis=2)[..., 0]
        n_in = np.take_along_axis(np.broadcast_to(Nrm, h.shape), i_in, axis=2)[..., 0]
        n_out = np.take_along_axis(gapv, i_out, axis=2)[..., 0] / np.maximum(d_out, 1e-12)
        inside = h_max <= 0.0
        use_in = inside | (d_out < 1e-12)
        return np.where(inside, h_max, d_out), np.where(use_in, n_in, n_out)

    def _pushes(self, found, walls, P):
        """Worlds (S,) that still overlap by more than the tolerance, and the summed
        (Jacobi) push (S, N)."""
        tol = _PROJECTION_TOL_M
        count = _row_count(walls < -tol)
        delta = np.zeros_like(P)
        for gap, direc, kind in found:
            if not gap.size:
                continue
            pen = np.maximum(-gap, 0.0)
            count += _row_count(pen > tol)
            if kind is None:  # UGV pairs: half the overlap each, i away from j
                m = gap.shape[1]
                half = np.empty((gap.shape[0], 2 * m), dtype=complex)  # [+h, -h]
                pen *= 0.5
                np.multiply(pen, direc, out=half[:, :m])
                np.negative(half[:, :m], out=half[:, m:])
                # summed in pair order per robot (as a product with the incidence matrix)
                delta += half[:, self._push_terms].sum(axis=1)
            else:
                delta += _sum_last(pen * direc)
        return count > 0, delta

    def _clip(self, P: np.ndarray) -> np.ndarray:
        """P with both coordinates clipped to the centre limit (new array)."""
        h = self._half
        out = np.empty_like(P)
        np.maximum(_parts(P), -h, out=_parts(out))
        np.minimum(_parts(out), h, out=_parts(out))
        return out

    def _project(self, P: np.ndarray, w: np.ndarray):
        """Remove overlaps in worlds ``w``; returns (P, new contact states, total push).

        Jacobi iterations over the worlds that still overlap (active set), then the
        contact rule of the module docstring on the gaps before and after.
        """
        P0 = P
        first = self._detect(P, w)
        deepest = min([float(first[1].min())] + [float(g.min()) for g, _, _ in first[0] if g.size])
        act = ()
        if deepest < -_PROJECTION_TOL_M:  # (whole-array minima are cheap; per-world ones not)
            over, delta = self._pushes(*first, P)
            act = np.flatnonzero(over)
        if len(act):
            P = P.copy()
            Pa = self._clip(P[act] + delta[act])
            for _ in range(MAX_PROJECTION_ITERATIONS - 1):
                keep, delta = self._pushes(*self._detect(Pa, w[act]), Pa)
                if not keep.any():
                    break
                P[act] = Pa
                act, Pa = act[keep], self._clip(Pa[keep] + delta[keep])
            P[act] = Pa
            last = self._detect(P, w)
        else:
            last = first
        states = self._contact_states(w)
        new_states = []
        for (g_pre, _, _), (g_post, _, _), prev in zip(first[0], last[0], states[:-1], strict=True):
            new_states.append((g_pre < 0.0) | (prev & (g_post <= self._slop)))
        new_states.append((first[1] < 0.0) | (states[-1] & (last[1] <= self._slop)))
        return P, new_states, P - P0

    def _contact_states(self, w: np.ndarray) -> list[np.ndarray]:
        names = self._contact_names()
        return [getattr(self, name)[w] for name, _ in names]

    def _contact_names(self) -> list[tuple[str, int]]:
        """Contact-state arrays in the order of :meth:`_detect`, with their column."""
        names = []
        if self._npairs:
            names.append(("_in_pair", 0))
        if self._circ_c.shape[1]:
            names.append(("_in_circ", 1))
        if self._poly_a.shape[1]:
            names.append(("_in_poly", 1))
        names.append(("_in_wall", 2))
        return names

    def _store_contacts(self, w: np.ndarray, states: list[np.ndarray]) -> np.ndarray:
        """Save the new contact states of worlds ``w``; return their begins (S, 3)."""
        counts = np.zeros((w.size, 3), dtype=np.int64)
        for (name, col), new in zip(self._contact_names(), states, strict=True):
            arr = getattr(self, name)
            began = new & ~arr[w]
            counts[:, col] += np.rint(_row_count(began)).astype(np.int64)
            arr[w] = new
        return counts

    def step_reference(self, u) -> None:
        """:meth:`step` (every world) in numpy (module docstring): the same model, the
        same results to rounding; slower."""
        u = check_batch_command(u, self.batch_size, self.n, None)
        U = np.ascontiguousarray(u).view(np.complex128)[..., 0]
        b, n = self.batch_size, self.n
        blk = max(1, BLOCK_ROBOTS // n)
        blocks = [slice(lo, min(lo + blk, b)) for lo in range(0, b, blk)]
        P0, z0, om0 = self._P, self._z, self._omega
        P1 = np.empty((b, n), dtype=complex)
        z1 = np.empty((b, n), dtype=complex)
        s = np.empty((b, n))
        sat = np.empty((b, n), dtype=bool)
        busy = np.empty(b, dtype=bool)
        any_sat = []
        owned = False  # U is a view of the caller's array until a command is capped
        for sl in blocks:  # commands, contact-free motion, broad phase
            Ub, sb = U[sl], s[sl]
            np.abs(Ub, out=sb)
            satb = np.greater(sb, self._u_free, out=sat[sl])
            any_sat.append(bool(satb.any()))
            if any_sat[-1]:
                big = sb > self._u_cap
                if big.any():
                    scale = np.where(big, self._u_cap / np.where(big, sb, 1.0), 1.0)
                    if not owned:
                        U, owned = U.copy(), True
                    U[sl] = Ub * scale
                    sb *= scale
            busy[sl] = self._busy(P0[sl], sl)
            P1[sl], z1[sl] = self._advance_free(P0[sl], z0[sl], U[sl], sb, self._frame_dt)
        i = np.flatnonzero(sat) if any(any_sat) else ()
        if len(i):
            Pf, zf = P1.reshape(-1), z1.reshape(-1)
            Pf[i], zf[i] = self._midpoint_substeps(
                P0.reshape(-1)[i],
                z0.reshape(-1)[i],
                U.reshape(-1)[i],
                om0.reshape(-1)[i],
                self.substeps,
            )
        collisions = np.zeros((b, 3), dtype=np.int64)
        w = np.flatnonzero(busy)
        pw = None  # total push of the worlds w
        if w.size:
            if self._intervals == 1:
                Pw, zw = P1[w], z1[w]
                Pw, states, pw = self._project(Pw, w)
                collisions[w] = self._store_contacts(w, states)
            else:
                Pw, zw = P0[w], z0[w]
                pw = np.zeros_like(Pw)
                per = self.substeps // self._intervals
                Uw, sw, satw, omw = U[w], s[w], sat[w], om0[w]
                for _ in range(self._intervals):
                    Pw, zw = self._advance(Pw, zw, Uw, sw, satw, omw, per)
                    Pw, states, pw = self._project(Pw, w)
                    collisions[w] += self._store_contacts(w, states)
            P1[w] = Pw
            z1[w] = zw
        V = np.empty((b, n), dtype=complex)
        Vp = np.empty((b, n), dtype=complex)
        omega = np.empty((b, n))
        travel = np.empty((b, n, 2))
        cuts = None
        if w.size:
            cuts = [0, w.size]
            if len(blocks) > 1:
                cuts = np.searchsorted(w, [sl.start for sl in blocks] + [b]).tolist()
        for k, (sl, sat_b) in enumerate(zip(blocks, any_sat, strict=True)):
            push = None
            if cuts is not None and cuts[k + 1] > cuts[k]:
                lo, hi = cuts[k], cuts[k + 1]
                push = (w[lo:hi] - sl.start, pw[lo:hi]) if sl.start else (w[lo:hi], pw[lo:hi])
            lim = s[sl] if sat_b else None
            self._finish_block(sl, U, P0, z0, P1, z1, lim, push, V, Vp, omega, travel)
        self._P, self._z = P1, z1
        self._V, self._Vp, self._omega = V, Vp, omega
        self._wheel = self._wheel + travel
        self._wheel_speeds = travel * (1.0 / self._frame_dt)
        self._collisions = collisions
        self._publish()

    def _finish_block(self, sl, U, P0, z0, P1, z1, speeds, push, V, Vp, omega, travel):
        """Normalise the headings of the worlds ``sl`` and write their velocities and
        encoder travel (into the given arrays); ``push`` = (local worlds, total push).

        ``speeds`` (the block's |u|) when a command of the block saturates, else None:
        the wheel-speed limit is then applied to the robots with ``|u| > (1 - 1e-6) ·
        max_point_speed_mps``. For the others ``|v| + c |b ω| <= sqrt(1 + c²) |u|`` is
        below ``v_top`` by far more than the rounding, so their factor is exactly 1 and
        skipping them changes no bit (the plain form limits the whole block)."""
        z1 = z1[sl]
        mag = np.abs(z1)
        np.divide(1.0, mag, out=mag)
        z1 *= mag  # z1 /= |z1|: numpy divides by a real as a product with its reciprocal
        # velocities at the end: the limited law at the final heading
        wv = z1.conjugate() * U[sl]
        if speeds is not None:
            j = np.flatnonzero(speeds > (1.0 - 1e-6) * self._u_free)
            wf = wv.reshape(-1)
            wj = wf[j]
            wj *= self._limit(wj)
            wf[j] = wj
        Vb = np.multiply(wv.real, z1, out=V[sl])
        if push is not None:
            w, pw = push
            mag = np.abs(pw)
            nrm = pw / np.maximum(mag, _TINY)
            Vw = Vb[w]
            into = np.minimum(Vw.real * nrm.real + Vw.imag * nrm.imag, 0.0)
            Vb[w] = np.where(mag > 0.0, Vw - into * nrm, Vw)
        om = np.multiply(wv.imag, 1.0 / self._b, out=omega[sl])
        np.add(Vb, (1j * self._b) * (om * z1), out=Vp[sl])
        # encoders: travel along the mid-frame heading and the turn, clipped to the limit
        z0 = z0[sl]
        dz = z1 * z0.conjugate()
        if dz.size >= 1024:  # contiguous copies: arctan2 is 2× faster on them
            parts = np.empty((2,) + dz.shape)
            parts[0] = dz.imag
            parts[1] = dz.real
            turn = np.arctan2(parts[0], parts[1], out=parts[0])
        else:
            turn = np.arctan2(dz.imag, dz.real)
        turn *= self._half_base
        zmid = z0 + z1
        dP = P1[sl] - P0[sl]
        ds = (dP.real * zmid.real + dP.imag * zmid.imag) / np.abs(zmid)
        tr = travel[sl]
        np.add(ds, turn, out=tr[..., 0])
        np.subtract(ds, turn, out=tr[..., 1])
        tr *= self._inv_rw
        limit = self._w_max * self._frame_dt
        np.maximum(tr, -limit, out=tr)
        np.minimum(tr, limit, out=tr)
