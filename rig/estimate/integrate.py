"""Gyroscope integration on the unit sphere: every step is ``q_{k+1} = q_k ⊗ exp(φ_k / 2)``.

Methods (:data:`METHODS`), all on the manifold (a rotation vector ``φ_k`` in the tangent space at ``q_k``, mapped
back by the exponential; never Euler steps on the four components):

``zoh``
    Each rate sample held over the step after it, ``φ_k = ω_k·Δt_k`` (what scipy, ahrs, imufusion and vqf do).
``causal4``
    Fourth order, causal (for live): the rate over ``[t_k, t_{k+1}]`` is the cubic through samples
    ``k-2 … k+1``; ``φ_k`` is the two-point Gauss–Magnus step ``h/2·(ω_a + ω_b) + √3/12·h²·(ω_a × ω_b)`` with
    ``ω_a, ω_b`` the cubic at ``t_k + (1/2 ∓ √3/6)·h``. Lower order (linear, quadratic) on the first steps of
    a segment, where fewer samples exist.
``centred4``
    The same with the cubic through ``k-1 … k+2`` (one sample of look-ahead; the interval sits in the middle of
    the stencil, which is several times more accurate). The offline default for rate samples.
``deltaq``
    Exact composition of device rotation increments (Xsens DeltaQ): ``q_k = q_{k-1} ⊗ Δq_k``.
``deltatheta``
    Angle increments (VectorNav DeltaTheta) with Ignagni's three-sample coning correction (below).

Increments: row ``k`` of ``delta_q_wxyz`` / ``delta_theta_rad`` is the device's increment over the interval
*ending* at ``t_k`` (since the previous output, as Xsens and VectorNav define them); row 0's is not used.

Ignagni's algorithm (M. B. Ignagni, "Efficient class of optimized coning compensation algorithms", J. Guidance,
Control, and Dynamics 19(2), 1996): over three consecutive increments ``θ1, θ2, θ3`` the rotation vector is
``θ1 + θ2 + θ3 + 9/20·θ1×θ3 + 27/40·θ2×(θ3 − θ1)``. The coefficients come from matching the series of the
Bortz equation ``φ' = ω + ½·φ×ω + …`` for pure coning ``ω = Ω·(−sin α sin Ωt, sin α cos Ωt, 0)``: the exact
coning drift over the interval is ``½·Ω²·sin²α·(h − sin(Ωh)/Ω)`` along z, and the cross products of the three
increments, expanded in ``λ = Ω·h/3``, give ``a·(…)λ³ + b·(…)λ³`` terms that match it to ``λ⁵`` only for
``a = 9/20, b = 27/40`` (Miller's 33/80, 57/80 match a different, non-coning criterion and are ~80× worse under
coning). Orientations at the first and second increment of each triple use the one-sample-with-previous
(``θ + 1/12·θ_prev×θ``) and two-sample (``θ1 + θ2 + 2/3·θ1×θ2``) corrections from the triple's start; only the
triple ends are chained, so their lower order does not accumulate.

Time and gaps: the input times must not decrease; a sample earlier than one before it (out of order) is dropped
and counted. A sample whose time equals the newest kept one (a device clock coarser than its rate, a resend) is
kept: the zero step integrates nothing (no increment is composed, no stencil uses it), and its row gets the
orientation of the earlier sample at that time. One with a non-finite time or rate, or a rate beyond
``MAX_RATE_RAD_S`` (no sensor measures one: a corrupt value), is dropped, counted with its time, and the step over
it is a gap. A step longer than ``GAP_FACTOR`` × the nominal step (the median, unless given), or onto a sample
flagged ``gap_before``, is a gap: the step across it uses the hold rule ``φ = ω_k·Δt`` (increments: the device's
own increment), no stencil reaches across it, and it is listed in the report.

The batch path runs a compiled (numba, ``cache=True``) loop when numba imports and a vectorised numpy path
otherwise (or with ``IMURIG_NO_NUMBA=1``); :class:`StreamingIntegrator` runs the same per-step kernel one sample
at a time and agrees with the batch to 1e-12.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from imurig import quat

METHODS = ("zoh", "causal4", "centred4", "deltaq", "deltatheta")
RATE_METHODS = ("zoh", "causal4", "centred4")
STREAMING_METHODS = ("zoh", "causal4")
DEFAULT_RATE_METHOD = "centred4"
DEFAULT_STREAMING_METHOD = "causal4"
GAP_FACTOR = 2.5   # a step longer than this times the nominal step is a gap
#: a rate component beyond this (rad/s, ≈ 57,000 °/s; gyros measure up to a few thousand °/s) is not a
#: measurement but a corrupt value: the sample is dropped as invalid and the step over it is a gap
MAX_RATE_RAD_S = 1000.0
#: how many invalid samples' times a report keeps (the count is exact)
REPORT_TIMES = 5
NOMINAL_SAMPLE = 65536   # batch: steps whose median is the nominal step
NOMINAL_WARMUP_STEPS = 8   # streaming: steps whose median becomes the nominal step when none is given

_MODE = {"zoh": 0, "causal4": 1, "centred4": 2}
_G1 = 0.5 - math.sqrt(3.0) / 6.0   # Gauss-Legendre nodes on [0, 1]
_G2 = 0.5 + math.sqrt(3.0) / 6.0
_MAGNUS = math.sqrt(3.0) / 12.0
_SMALL = quat.SMALL_ANGLE_RAD
_SERIES_MAX_RAD2 = 0.01   # |φ|² below which the step exponential uses its series (|φ| < 0.1 rad)
UNIFORM_TOL = 1e-9   # steps equal to this relative tolerance (float rounding of t) use the exact uniform weights


def _uniform_weights() -> np.ndarray:
    """``W[p, g, j]``: cubic Lagrange weight of node j of 4 equally spaced nodes, the step starting at node p,
    evaluated at Gauss point g (0: 1/2 − √3/6, 1: 1/2 + √3/6 of the step)."""
    out = np.empty((3, 2, 4))
    for p in range(3):
        for g, x in enumerate((_G1, _G2)):
            for j in range(4):
                num = 1.0
                den = 1.0
                for i in range(4):
                    if i != j:
                        num *= x - (i - p)
                        den *= j - i
                out[p, g, j] = num / den
    return out


_W_UNIFORM = _uniform_weights()


@dataclass
class IntegrationReport:
    """What the integrator saw.

    ``kept_indices``: input rows used, in order (the output rows correspond to these). ``gap_indices``: output
    row index of the sample *after* each gap; ``gap_durations_s`` the length of those steps. ``dropped_*``:
    input rows left out (time earlier than an earlier row's; non-finite time, rate or increment, or a rate beyond
    :data:`MAX_RATE_RAD_S`); ``invalid_times_s`` the times of the first :data:`REPORT_TIMES` invalid rows (NaN
    where the time itself is not finite). ``repeated_times``: rows kept whose time equals the previous kept row's
    (they have its orientation).
    """

    nominal_dt_s: float = float("nan")
    gap_indices: list[int] = field(default_factory=list)
    gap_durations_s: list[float] = field(default_factory=list)
    dropped_out_of_order: int = 0
    dropped_invalid: int = 0
    invalid_times_s: list[float] = field(default_factory=list)
    repeated_times: int = 0
    bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    method: str = DEFAULT_RATE_METHOD
    kept_indices: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    compiled: bool = False

    def invalid_summary(self) -> str:
        """One phrase on the invalid samples dropped (empty when none): how many and when."""
        return invalid_summary(self.dropped_invalid, self.invalid_times_s)

    def summary(self) -> str:
        longest = f" (longest {max(self.gap_durations_s):.3g} s)" if self.gap_durations_s else ""
        return (f"method {self.method}, nominal step {self.nominal_dt_s * 1e3:.3f} ms, "
                f"{len(self.gap_indices)} gaps{longest}, "
                f"{self.dropped_out_of_order} out-of-order and {self.dropped_invalid} invalid samples "
                f"dropped, {self.repeated_times} repeated times kept, "
                f"bias [{', '.join(f'{b:.3g}' for b in self.bias_rad_s)}] rad/s")


def invalid_summary(count: int, times_s) -> str:
    """One phrase on ``count`` invalid samples dropped, the first of them at ``times_s`` (s); empty when none. The
    batch report and the live stream say it alike."""
    if not count:
        return ""
    times = ", ".join(f"{t:.4f} s" for t in times_s)
    more = ", ..." if count > len(times_s) else ""
    return (f"{count} invalid sample(s) dropped (a rate not finite or beyond {MAX_RATE_RAD_S:g} rad/s, or no "
            f"time), at {times}{more}; each is a gap, not integrated across")


# ----------------------------------------------------------------------------------------------------------------
# Scalar kernels: plain Python on floats/arrays, compiled by numba when it imports (same source, same arithmetic).

def _phi_step(t, w, s, m, k, mode, phi):
    """Rotation vector of the step ``t[k] → t[k+1]`` into ``phi`` (3,): hold (``mode`` 0) or Gauss–Magnus on
    the degree ``m-1`` Lagrange interpolant of samples ``s … s+m-1``."""
    h = t[k + 1] - t[k]
    if mode == 0 or m < 2:
        phi[0] = w[k, 0] * h
        phi[1] = w[k, 1] * h
        phi[2] = w[k, 2] * h
        return
    if m == 4:
        tol = UNIFORM_TOL * h
        if (abs(t[s + 1] - t[s] - h) < tol and abs(t[s + 2] - t[s + 1] - h) < tol
                and abs(t[s + 3] - t[s + 2] - h) < tol):
            p = k - s
            wa = _W_UNIFORM[p, 0]
            wb = _W_UNIFORM[p, 1]
            ax = wa[0] * w[s, 0] + wa[1] * w[s + 1, 0] + wa[2] * w[s + 2, 0] + wa[3] * w[s + 3, 0]
            ay = wa[0] * w[s, 1] + wa[1] * w[s + 1, 1] + wa[2] * w[s + 2, 1] + wa[3] * w[s + 3, 1]
            az = wa[0] * w[s, 2] + wa[1] * w[s + 1, 2] + wa[2] * w[s + 2, 2] + wa[3] * w[s + 3, 2]
            bx = wb[0] * w[s, 0] + wb[1] * w[s + 1, 0] + wb[2] * w[s + 2, 0] + wb[3] * w[s + 3, 0]
            by = wb[0] * w[s, 1] + wb[1] * w[s + 1, 1] + wb[2] * w[s + 2, 1] + wb[3] * w[s + 3, 1]
            bz = wb[0] * w[s, 2] + wb[1] * w[s + 1, 2] + wb[2] * w[s + 2, 2] + wb[3] * w[s + 3, 2]
            c = _MAGNUS * h * h
            phi[0] = 0.5 * h * (ax + bx) + c * (ay * bz - az * by)
            phi[1] = 0.5 * h * (ay + by) + c * (az * bx - ax * bz)
            phi[2] = 0.5 * h * (az + bz) + c * (ax * by - ay * bx)
            return
    xa = _G1 * h
    xb = _G2 * h
    ax = 0.0
    ay = 0.0
    az = 0.0
    bx = 0.0
    by = 0.0
    bz = 0.0
    t0 = t[k]
    for j in range(m):
        tj = t[s + j] - t0
        na = 1.0
        nb = 1.0
        den = 1.0
        for i in range(m):
            if i != j:
                ti = t[s + i] - t0
                den *= tj - ti
                na *= xa - ti
                nb *= xb - ti
        inv = 1.0 / den
        la = na * inv
        lb = nb * inv
        ax += la * w[s + j, 0]
        ay += la * w[s + j, 1]
        az += la * w[s + j, 2]
        bx += lb * w[s + j, 0]
        by += lb * w[s + j, 1]
        bz += lb * w[s + j, 2]
    c = _MAGNUS * h * h
    phi[0] = 0.5 * h * (ax + bx) + c * (ay * bz - az * by)
    phi[1] = 0.5 * h * (ay + by) + c * (az * bx - ax * bz)
    phi[2] = 0.5 * h * (az + bz) + c * (ax * by - ay * bx)


def _compose_rotvec(q, px, py, pz):
    """``q ← normalize(q ⊗ exp(φ/2))`` in place for the (4,) state ``q``."""
    a2 = px * px + py * py + pz * pz
    if a2 < _SERIES_MAX_RAD2:
        # Taylor series of cos(|φ|/2) and sin(|φ|/2)/|φ| in |φ|²; truncation < 3e-20 below 0.1 rad
        dw = 1.0 + a2 * (-1.0 / 8.0 + a2 * (1.0 / 384.0 + a2 * (-1.0 / 46080.0 + a2 * (1.0 / 10321920.0))))
        sc = 0.5 + a2 * (-1.0 / 48.0 + a2 * (1.0 / 3840.0 + a2 * (-1.0 / 645120.0 + a2 * (1.0 / 185794560.0))))
    else:
        angle = math.sqrt(a2)
        sc = math.sin(0.5 * angle) / angle
        dw = math.cos(0.5 * angle)
    dx = px * sc
    dy = py * sc
    dz = pz * sc
    w0 = q[0]
    x0 = q[1]
    y0 = q[2]
    z0 = q[3]
    w1 = w0 * dw - x0 * dx - y0 * dy - z0 * dz
    x1 = w0 * dx + x0 * dw + y0 * dz - z0 * dy
    y1 = w0 * dy - x0 * dz + y0 * dw + z0 * dx
    z1 = w0 * dz + x0 * dy - y0 * dx + z0 * dw
    # renormalise by one Newton step for 1/sqrt near 1 (|q|² = 1 + ε → 1 + O(ε²)): no sqrt or division on the
    # serial path from one step to the next
    n = 1.5 - 0.5 * (w1 * w1 + x1 * x1 + y1 * y1 + z1 * z1)
    q[0] = w1 * n
    q[1] = x1 * n
    q[2] = y1 * n
    q[3] = z1 * n


def _rates_loop(t, w, gap, starts, ends, mode, q0, out):
    """Batch loop over all steps (``gap`` (M-1,) bool; ``starts``/``ends`` first/last sample index of each
    gap-free segment, in order); writes (M, 4) ``out``."""
    q = np.empty(4)
    phi = np.empty(3)
    for i in range(4):
        q[i] = q0[i]
        out[0, i] = q0[i]
    n = t.shape[0]
    seg = 0
    for k in range(n - 1):
        while k > ends[seg]:
            seg += 1
        if gap[k] or mode == 0:
            _phi_step(t, w, k, 1, k, 0, phi)
        else:
            a = starts[seg]
            b = ends[seg]
            if mode == 1:
                m = min(4, k - a + 2)
                s = k + 2 - m
                if k == a + 2:
                    # the stencil is full for the first time: redo the segment's first two (lower-order) steps
                    # with it, from the segment's first orientation (rows a+1, a+2 keep what they showed)
                    for i in range(4):
                        q[i] = out[a, i]
                    _phi_step(t, w, a, 4, a, mode, phi)
                    _compose_rotvec(q, phi[0], phi[1], phi[2])
                    _phi_step(t, w, a, 4, a + 1, mode, phi)
                    _compose_rotvec(q, phi[0], phi[1], phi[2])
            else:
                m = min(4, b - a + 1)
                s = min(max(k - 1, a), b - m + 1)
            _phi_step(t, w, s, m, k, mode, phi)
        _compose_rotvec(q, phi[0], phi[1], phi[2])
        for i in range(4):
            out[k + 1, i] = q[i]


def _compose_dq_loop(q0, dq, out):
    """``out[0] = q0``, ``out[k] = normalize(out[k-1] ⊗ dq[k])`` (row 0 of ``dq`` unused)."""
    w0 = q0[0]
    x0 = q0[1]
    y0 = q0[2]
    z0 = q0[3]
    out[0, 0] = w0
    out[0, 1] = x0
    out[0, 2] = y0
    out[0, 3] = z0
    for k in range(1, dq.shape[0]):
        dw = dq[k, 0]
        dx = dq[k, 1]
        dy = dq[k, 2]
        dz = dq[k, 3]
        w1 = w0 * dw - x0 * dx - y0 * dy - z0 * dz
        x1 = w0 * dx + x0 * dw + y0 * dz - z0 * dy
        y1 = w0 * dy - x0 * dz + y0 * dw + z0 * dx
        z1 = w0 * dz + x0 * dy - y0 * dx + z0 * dw
        n = 1.0 / math.sqrt(w1 * w1 + x1 * x1 + y1 * y1 + z1 * z1)
        w0 = w1 * n
        x0 = x1 * n
        y0 = y1 * n
        z0 = z1 * n
        out[k, 0] = w0
        out[k, 1] = x0
        out[k, 2] = y0
        out[k, 3] = z0


# Streaming state vector layout (one float64 array, so one compiled call per sample and no allocation).
_S_Q, _S_Q_START, _S_T, _S_W, _S_PHI = 0, 4, 8, 12, 24
_S_N, _S_LAST_T, _S_NOMINAL, _S_FIXED, _S_WARM_N, _S_WARM = 27, 28, 29, 30, 31, 32
_S_STEPS, _S_GAPS, _S_DROPPED, _S_MODE, _S_BIAS = 40, 41, 42, 43, 44
_S_PENDING_GAP = 47   # 1.0 after an invalid sample was dropped: the next step is a gap
_S_REPEATED = 48      # samples taken whose time equals the newest one's (a zero step: nothing integrated)
_S_SIZE = 49


def _stream_update(st, t, gx, gy, gz, gap_before):
    """One streaming sample into the state vector ``st`` (layout ``_S_*``): drop checks, nominal step learning,
    window shift, and the step (hold across gaps; for ``causal4`` the segment's first full stencil redoes its
    first two steps, as :func:`_rates_loop` does)."""
    gx -= st[_S_BIAS]
    gy -= st[_S_BIAS + 1]
    gz -= st[_S_BIAS + 2]
    # abs(x) <= MAX is False for NaN too: one test for a non-finite and an impossible rate
    if not (math.isfinite(t) and abs(gx) <= MAX_RATE_RAD_S and abs(gy) <= MAX_RATE_RAD_S
            and abs(gz) <= MAX_RATE_RAD_S):
        st[_S_DROPPED] += 1.0
        st[_S_PENDING_GAP] = 1.0
        return
    if t == st[_S_LAST_T]:
        # a zero step integrates nothing: the sample shows the orientation of the one before at its time; a gap
        # flagged on it belongs to the next step (as the batch carries it)
        st[_S_REPEATED] += 1.0
        if gap_before:
            st[_S_PENDING_GAP] = 1.0
        return
    if not (t > st[_S_LAST_T]):
        st[_S_DROPPED] += 1.0
        return
    if st[_S_PENDING_GAP] != 0.0:
        gap_before = True
        st[_S_PENDING_GAP] = 0.0
    q = st[_S_Q:_S_Q + 4]
    q_start = st[_S_Q_START:_S_Q_START + 4]
    tb = st[_S_T:_S_T + 4]
    wb = st[_S_W:_S_W + 12].reshape((4, 3))
    phi = st[_S_PHI:_S_PHI + 3]
    for i in range(3):
        tb[i] = tb[i + 1]
        wb[i, 0] = wb[i + 1, 0]
        wb[i, 1] = wb[i + 1, 1]
        wb[i, 2] = wb[i + 1, 2]
    tb[3] = t
    wb[3, 0] = gx
    wb[3, 1] = gy
    wb[3, 2] = gz
    n = int(st[_S_N])
    if n == 0:
        for i in range(4):
            q_start[i] = q[i]
        st[_S_N] = 1.0
        st[_S_LAST_T] = t
        return
    dt = t - st[_S_LAST_T]
    if st[_S_FIXED] == 0.0 and st[_S_WARM_N] < NOMINAL_WARMUP_STEPS:
        c = int(st[_S_WARM_N])
        st[_S_WARM + c] = dt
        c += 1
        st[_S_WARM_N] = c
        if c == NOMINAL_WARMUP_STEPS:
            ordered = np.sort(st[_S_WARM:_S_WARM + NOMINAL_WARMUP_STEPS])   # once per integrator
            mid = NOMINAL_WARMUP_STEPS // 2
            st[_S_NOMINAL] = 0.5 * (ordered[mid - 1] + ordered[mid])
        else:
            smallest = st[_S_WARM]
            for i in range(1, c):
                smallest = min(smallest, st[_S_WARM + i])
            st[_S_NOMINAL] = smallest
    mode = int(st[_S_MODE])
    hold = gap_before or dt > GAP_FACTOR * st[_S_NOMINAL]
    if hold or mode == 0:
        _phi_step(tb, wb, 2, 1, 2, 0, phi)
    else:
        m = min(4, n + 1)
        if mode == 1 and n == 3:
            for i in range(4):
                q[i] = q_start[i]
            _phi_step(tb, wb, 0, 4, 0, mode, phi)
            _compose_rotvec(q, phi[0], phi[1], phi[2])
            _phi_step(tb, wb, 0, 4, 1, mode, phi)
            _compose_rotvec(q, phi[0], phi[1], phi[2])
        _phi_step(tb, wb, 4 - m, m, 2, mode, phi)
    _compose_rotvec(q, phi[0], phi[1], phi[2])
    st[_S_STEPS] += 1.0
    if hold:
        st[_S_GAPS] += 1.0
        st[_S_N] = 1.0
        for i in range(4):
            q_start[i] = q[i]
    else:
        st[_S_N] = n + 1.0
    st[_S_LAST_T] = t


def _stream_block(st, t, w, gap, out):
    """:func:`_stream_update` over the rows of one block (``gap`` (n,) bool), ``out[i]`` the orientation after
    row i: one compiled call per block instead of one per sample."""
    for i in range(t.shape[0]):
        _stream_update(st, t[i], w[i, 0], w[i, 1], w[i, 2], gap[i])
        for j in range(4):
            out[i, j] = st[_S_Q + j]


_HAVE_NUMBA = False
if os.environ.get("IMURIG_NO_NUMBA", "") not in ("1", "true", "yes"):
    try:
        import numba
    except ImportError:   # a core dependency, but a platform without its wheels still runs: the numpy path does
        numba = None      # the same
    if numba is not None:
        _phi_step = numba.njit(cache=True, error_model="numpy")(_phi_step)
        _compose_rotvec = numba.njit(cache=True, error_model="numpy")(_compose_rotvec)
        _rates_loop = numba.njit(cache=True, error_model="numpy")(_rates_loop)
        _compose_dq_loop = numba.njit(cache=True, error_model="numpy")(_compose_dq_loop)

        _stream_update = numba.njit(cache=True, error_model="numpy")(_stream_update)
        _stream_block = numba.njit(cache=True, error_model="numpy")(_stream_block)
        _HAVE_NUMBA = True


def have_numba() -> bool:
    """True when the compiled kernels are in use."""
    return _HAVE_NUMBA


def _entry_point(kernel, *example_args):
    """The compiled function of ``kernel`` for the argument types of ``example_args``, called without the
    dispatcher (which resolves the types of every argument on every call: ~0.3 µs, more than the kernel's own
    work for one sample). The caller must pass exactly those types; here that is the state vector (the
    integrator's own float64 array) and scalars, which are converted (``float``/``bool``) by the entry point itself
    and raise ``TypeError`` when they cannot be. Without numba, or where the compiled function is not found (a
    numba that keeps it elsewhere), the kernel itself."""
    if not _HAVE_NUMBA:
        return kernel
    kernel(*example_args)                       # compile it, or load it from numba's cache
    try:
        return kernel.overloads[tuple(numba.typeof(a) for a in example_args)].entry_point
    except (AttributeError, KeyError):
        return kernel


def warm_up() -> None:
    """Compile (or load from cache) the numba kernels now, so that first-call JIT time is not counted later."""
    t = np.arange(6, dtype=np.float64) * 0.01
    w = np.zeros((6, 3))
    for method in RATE_METHODS:
        integrate(t, w, method=method)
    integrate(t, None, method="deltaq", delta_q_wxyz=np.tile(quat.IDENTITY, (6, 1)))
    s = StreamingIntegrator()
    s.update(0.0, (0.0, 0.0, 0.0))
    s.update(0.01, (0.0, 0.0, 0.0))
    s.update_block(np.array([0.02, 0.03]), np.zeros((2, 3)))


# ----------------------------------------------------------------------------------------------------------------
# Batch preparation shared by all methods.

def _prepare(t_s, columns, gap_before, nominal_dt_s, report, max_abs=np.inf):
    """Drop invalid and non-increasing rows; find gaps. Returns (t, kept columns, gap (M-1,) bool, tied): the rows
    with increasing times, and ``tied`` (N,) bool (or None) the valid rows whose time equals the newest kept one
    (left out of the integration, given their neighbour's orientation by :func:`_with_ties`). A value beyond
    ``max_abs`` is invalid, and a dropped invalid row is a gap before the next kept one."""
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    dt = np.diff(t)
    # |x| <= max_abs is False for NaN as well: one test for both
    if (len(t) and math.isfinite(t[0]) and math.isfinite(t[-1]) and bool((dt > 0.0).all())
            and all(bool((np.abs(c) <= max_abs).all()) for c in columns)):
        # fast path: every row valid and increasing, nothing to copy
        report.kept_indices = np.arange(len(t))
        return (*_find_gaps(t, dt, list(columns), gap_before, nominal_dt_s, report, None), None)
    valid = np.isfinite(t)
    for c in columns:
        valid &= (np.abs(c) <= max_abs).all(axis=1)
    report.dropped_invalid = int((~valid).sum())
    report.invalid_times_s = [float(x) for x in t[~valid][:REPORT_TIMES]]
    if report.dropped_invalid:
        gap_before = ~valid if gap_before is None else (np.asarray(gap_before, dtype=bool).reshape(-1) | ~valid)
    keep = valid.copy()
    tied = np.zeros(len(t), dtype=bool)
    if len(t) > 1:
        prior = np.maximum.accumulate(np.where(valid, t, -np.inf))
        keep[1:] &= t[1:] > prior[:-1]
        tied[1:] = valid[1:] & (t[1:] == prior[:-1])
    report.dropped_out_of_order = int((valid & ~keep & ~tied).sum())
    report.repeated_times = int(tied.sum())
    report.kept_indices = np.flatnonzero(keep)
    t = t[keep]
    kept = [c[keep] for c in columns]
    return (*_find_gaps(t, np.diff(t), kept, gap_before, nominal_dt_s, report, keep),
            tied if report.repeated_times else None)


def _with_ties(q, report, tied):
    """The orientations ``q`` of the increasing rows with a row added for each tied row (``tied`` from
    :func:`_prepare`), the orientation of the kept row before it (same time: a zero step); ``report``'s
    ``kept_indices`` and ``gap_indices`` then count those rows too."""
    if tied is None:
        return q
    strict = report.kept_indices
    rows = np.sort(np.concatenate([strict, np.flatnonzero(tied)]))
    src = np.searchsorted(strict, rows, side="right") - 1      # each row's increasing row (itself, or the one before)
    report.gap_indices = np.searchsorted(src, report.gap_indices).tolist()
    report.kept_indices = rows
    return q[src]


def _find_gaps(t, dt, kept, gap_before, nominal_dt_s, report, keep):
    if nominal_dt_s is not None:
        report.nominal_dt_s = float(nominal_dt_s)
    elif len(dt):
        report.nominal_dt_s = nominal_step_s(dt)
    gap = dt > GAP_FACTOR * report.nominal_dt_s if len(dt) else np.zeros(0, dtype=bool)
    if gap_before is not None:
        gb = np.asarray(gap_before, dtype=bool).reshape(-1)
        n_in = len(t) if keep is None else len(keep)
        if len(gb) != n_in:
            raise ValueError(f"gap_before must have one entry per sample ({n_in}), got {len(gb)}")
        # a flag on a dropped row moves to the next kept row
        marks = np.cumsum(gb)[report.kept_indices]
        carried = np.diff(np.concatenate([[0], marks])) > 0
        gap = gap | carried[1:]
    report.gap_indices = (np.flatnonzero(gap) + 1).tolist()
    report.gap_durations_s = dt[gap].tolist()
    return t, kept, gap


def nominal_step_s(dt_s: np.ndarray) -> float:
    """The nominal step (s): the median positive step (a zero step, between samples given one time, is no sample
    interval), over at most ``NOMINAL_SAMPLE`` evenly strided steps (enough for a gap threshold, and it keeps 1e7
    samples fast); NaN without a positive step."""
    stride = max(1, len(dt_s) // NOMINAL_SAMPLE)
    steps = dt_s[::stride]
    steps = steps[steps > 0]
    return float(np.median(steps)) if len(steps) else math.nan


def _segments(gap: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """First and last sample index of each gap-free segment of the ``n`` samples (``gap`` (n-1,) bool)."""
    starts = np.concatenate([[0], np.flatnonzero(gap) + 1]).astype(np.int64)
    ends = np.concatenate([starts[1:] - 1, [n - 1]]).astype(np.int64)
    return starts, ends


def _rates_numpy(t, w, gap, starts, ends, mode, q0):
    """Vectorised twin of :func:`_rates_loop`: all step rotation vectors at once, then a doubling scan."""
    n = len(t)
    seg = np.cumsum(np.concatenate([[0], gap.astype(np.int64)]))
    seg_a, seg_b = starts[seg], ends[seg]
    out = np.empty((n, 4))
    out[0] = q0
    if n < 2:
        return out
    k = np.arange(n - 1)
    h = np.diff(t)
    phi = w[:-1] * h[:, None]
    if mode != 0:
        a, b = seg_a[:-1], seg_b[:-1]
        if mode == 1:
            m = np.minimum(4, k - a + 2)
            s = k + 2 - m
        else:
            m = np.minimum(4, b - a + 1)
            s = np.minimum(np.maximum(k - 1, a), b - m + 1)
        for order in (2, 3, 4):
            sel = np.flatnonzero((m == order) & ~gap)
            if len(sel):
                phi[sel] = _phi_numpy(t, w, k[sel], s[sel], order)
    dq = quat.from_rotvec(phi)
    if mode == 1:
        # the first full stencil of each segment redoes its first two steps (see _rates_loop): fold the
        # correction into the third step's increment, so that rows a+1, a+2 keep their values
        a = seg_a[:-1]
        third = np.flatnonzero((k == a + 2) & ~gap)
        if len(third):
            first = third - 2
            redo = quat.from_rotvec(np.concatenate([_phi_numpy(t, w, first, first, 4),
                                                    _phi_numpy(t, w, first + 1, first, 4)]))
            r0, r1 = redo[:len(third)], redo[len(third):]
            old_two = quat.multiply(dq[first], dq[first + 1])
            dq[third] = quat.multiply(quat.conjugate(old_two), quat.multiply(quat.multiply(r0, r1), dq[third]))
    out[1:] = quat.normalize(quat.multiply(q0, prefix_product(dq)))
    return out


def _phi_numpy(t, w, ks, ss, order):
    """Gauss–Magnus rotation vectors (n, 3) of steps ``ks`` on the degree ``order-1`` interpolant of samples
    ``ss … ss+order-1`` (vectorised :func:`_phi_step`)."""
    hs = t[ks + 1] - t[ks]
    nodes = t[ss[:, None] + np.arange(order)] - t[ks][:, None]          # (n, order)
    rates = w[ss[:, None] + np.arange(order)]                           # (n, order, 3)
    at = []
    for x in (_G1 * hs, _G2 * hs):
        lag = np.ones((len(ks), order))
        for j in range(order):
            for i in range(order):
                if i != j:
                    lag[:, j] *= (x - nodes[:, i]) / (nodes[:, j] - nodes[:, i])
        at.append(np.einsum("nj,njc->nc", lag, rates))
    wa, wb = at
    if order == 4:
        steps = np.diff(t[ss[:, None] + np.arange(4)], axis=1)
        uni = (np.abs(steps - hs[:, None]) < UNIFORM_TOL * hs[:, None]).all(axis=1)
        if uni.any():
            p = ks[uni] - ss[uni]
            r = rates[uni]
            wa[uni] = np.einsum("nj,njc->nc", _W_UNIFORM[p, 0], r)
            wb[uni] = np.einsum("nj,njc->nc", _W_UNIFORM[p, 1], r)
    return 0.5 * hs[:, None] * (wa + wb) + _MAGNUS * (hs * hs)[:, None] * np.cross(wa, wb)


def prefix_product(dq: np.ndarray) -> np.ndarray:
    """Running products ``P_i = dq_0 ⊗ dq_1 ⊗ … ⊗ dq_i`` of (N, 4) quaternions by a doubling scan."""
    p = np.array(dq, dtype=np.float64, copy=True)
    shift = 1
    n = len(p)
    while shift < n:
        p[shift:] = quat.multiply(p[:-shift], p[shift:])
        shift *= 2
    return p


def _compose_dq(q0: np.ndarray, dq: np.ndarray, use_numba: bool) -> np.ndarray:
    out = np.empty((len(dq), 4))
    if len(dq) == 0:
        return out
    if use_numba and _HAVE_NUMBA:
        _compose_dq_loop(q0, np.ascontiguousarray(dq), out)
        return out
    out[0] = q0
    if len(dq) > 1:
        out[1:] = quat.normalize(quat.multiply(q0, prefix_product(dq[1:])))
    return out


def compose_increments(q0: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Chain device rotation increments: ``out[0] = q0``, ``out[k] = normalize(out[k-1] ⊗ dq[k])`` for k ≥ 1 (row
    0 of ``dq`` (N, 4) is not used). The loop the batch ``deltaq`` method runs, for callers that continue a chain
    block by block."""
    q0 = quat.normalize(np.asarray(q0, dtype=np.float64).reshape(4))
    return _compose_dq(q0, np.asarray(dq, dtype=np.float64).reshape(-1, 4), True)


def ignagni_rotvecs(theta: np.ndarray, gap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-row rotation vectors of angle increments with Ignagni's 3-sample coning correction.

    ``theta`` (M, 3) rad, row k over ``(t_{k-1}, t_k]`` (row 0 unused); ``gap`` (M-1,) bool, True where the step
    onto row k+1 is a gap (the triples restart there). Returns ``(anchor (M,), phi (M, 3))``: row k's orientation is
    ``q[anchor[k]] ⊗ exp(phi[k]/2)``, where ``anchor[k]`` is the last row of the previous triple.
    """
    m = len(theta)
    anchor = np.zeros(m, dtype=np.int64)
    phi = np.zeros((m, 3))
    if m < 2:
        return anchor, phi
    th = np.asarray(theta, dtype=np.float64).copy()
    th[0] = 0.0
    rows = np.arange(1, m)
    seg_first = np.maximum.accumulate(np.where(np.concatenate([[True], gap[:-1]]), rows, 0))  # first step row
    pos = (rows - seg_first) % 3
    anchor[1:] = rows - pos - 1
    t1 = th[anchor[1:] + 1]
    t2 = th[np.minimum(anchor[1:] + 2, m - 1)]
    t3 = th[np.minimum(anchor[1:] + 3, m - 1)]
    # first of a triple: θ + 1/12·θ_prev×θ (exact for a linear rate); at a segment start θ_prev is unknown,
    # and the same coning term is 1/12·θ×θ_next
    has_prev = rows > seg_first
    has_next = np.zeros(m - 1, dtype=bool)
    has_next[:-1] = ~gap[1:]
    nxt = th[np.minimum(rows + 1, m - 1)]
    cone0 = np.where(has_prev[:, None], np.cross(th[rows - 1], t1),
                     np.where(has_next[:, None], np.cross(t1, nxt), 0.0))
    p0 = t1 + cone0 / 12.0
    p1 = t1 + t2 + 2.0 / 3.0 * np.cross(t1, t2)
    p2 = t1 + t2 + t3 + 9.0 / 20.0 * np.cross(t1, t3) + 27.0 / 40.0 * np.cross(t2, t3 - t1)
    phi[1:] = np.where((pos == 0)[:, None], p0, np.where((pos == 1)[:, None], p1, p2))
    return anchor, phi


def _integrate_deltatheta(q0: np.ndarray, theta: np.ndarray, gap: np.ndarray) -> np.ndarray:
    m = len(theta)
    out = np.empty((m, 4))
    if m == 0:
        return out
    out[0] = q0
    if m < 2:
        return out
    anchor, phi = ignagni_rotvecs(theta, gap)
    dq = quat.from_rotvec(phi)
    # rows that end a triple (or the segment / the input) start the next triple: chain only those
    rows = np.arange(1, m)
    is_end = np.zeros(m, dtype=bool)
    is_end[1:] = (anchor[1:] != np.concatenate([anchor[2:], [-1]]))
    ends = np.flatnonzero(is_end)
    chain = np.empty((len(ends) + 1, 4))
    chain[0] = q0
    chain[1:] = quat.normalize(quat.multiply(q0, prefix_product(dq[ends])))
    # anchors are 0 or an end row: map each to its chain entry
    where = np.zeros(m, dtype=np.int64)
    where[ends] = np.arange(1, len(ends) + 1)
    out[1:] = quat.normalize(quat.multiply(chain[where[anchor[rows]]], dq[rows]))
    return out


def integrate(t_s: np.ndarray, gyro_rad_s: np.ndarray | None, *, method: str | None = None,
              q0: np.ndarray = quat.IDENTITY, bias_rad_s: np.ndarray | None = None,
              delta_q_wxyz: np.ndarray | None = None, delta_theta_rad: np.ndarray | None = None,
              gap_before: np.ndarray | None = None, nominal_dt_s: float | None = None,
              use_numba: bool = True) -> tuple[np.ndarray, IntegrationReport]:
    """Integrate body-frame rates to ``q_ref_body`` at every kept sample time.

    Parameters
    ----------
    t_s : (N,) sample times, s (device clock).
    gyro_rad_s : (N, 3) body-frame angular rate, rad/s (may be None for the increment methods).
    method : one of :data:`METHODS`; None picks the most accurate one that applies: ``deltatheta`` when
        ``delta_theta_rad`` is given, else ``deltaq`` when ``delta_q_wxyz`` is, else ``centred4``.
    q0 : (4,) ``q_ref_body`` at the first kept sample.
    bias_rad_s : (3,) rad/s subtracted from every rate sample (rate methods only).
    delta_q_wxyz : (N, 4) device rotation increments, row k over ``(t_{k-1}, t_k]``.
    delta_theta_rad : (N, 3) device angle increments, rad, row k over ``(t_{k-1}, t_k]``.
    gap_before : (N,) bool, True where the device reports missing samples before a row (counter jump).
    nominal_dt_s : the nominal step for gap detection (default: the median step).
    use_numba : use the compiled loop when numba is available (the numpy path gives the same to ~1e-13).

    Returns
    -------
    q_ref_body : (M, 4) at ``t_s[report.kept_indices]``; row 0 is ``q0``.
    report : :class:`IntegrationReport`.

    Examples
    --------
    >>> t = np.arange(101) * 0.01
    >>> q, report = integrate(t, np.tile([0.0, 0.0, np.pi / 2], (101, 1)))
    >>> bool(np.allclose(q[-1], [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], atol=1e-12))
    True
    """
    if method is None:
        method = ("deltatheta" if delta_theta_rad is not None else
                  "deltaq" if delta_q_wxyz is not None else DEFAULT_RATE_METHOD)
    if method not in METHODS:
        raise ValueError(f"unknown integration method {method!r}; expected one of {', '.join(METHODS)}")
    q0 = quat.normalize(np.asarray(q0, dtype=np.float64).reshape(4))
    report = IntegrationReport(method=method)
    if method in RATE_METHODS:
        if gyro_rad_s is None:
            raise ValueError(f"method {method!r} needs gyro_rad_s (N, 3)")
        w = np.asarray(gyro_rad_s, dtype=np.float64).reshape(-1, 3)
        if bias_rad_s is not None:
            bias = np.asarray(bias_rad_s, dtype=np.float64).reshape(3)
            w = w - bias
            report.bias_rad_s = tuple(float(b) for b in bias)
        t, (w,), gap, tied = _prepare(t_s, [w], gap_before, nominal_dt_s, report, MAX_RATE_RAD_S)
        if len(t) == 0:
            return np.empty((0, 4)), report
        starts, ends = _segments(gap, len(t))
        mode = _MODE[method]
        if use_numba and _HAVE_NUMBA:
            out = np.empty((len(t), 4))
            _rates_loop(t, np.ascontiguousarray(w), gap, starts, ends, mode, q0, out)
            report.compiled = True
            return _with_ties(out, report, tied), report
        return _with_ties(_rates_numpy(t, w, gap, starts, ends, mode, q0), report, tied), report
    if method == "deltaq":
        if delta_q_wxyz is None:
            raise ValueError("method 'deltaq' needs delta_q_wxyz (N, 4)")
        dq = np.asarray(delta_q_wxyz, dtype=np.float64).reshape(-1, 4)
        t, (dq,), _, tied = _prepare(t_s, [dq], gap_before, nominal_dt_s, report)
        report.compiled = bool(use_numba and _HAVE_NUMBA)
        return _with_ties(_compose_dq(q0, quat.normalize(dq) if len(dq) else dq, use_numba), report, tied), report
    if delta_theta_rad is None:
        raise ValueError("method 'deltatheta' needs delta_theta_rad (N, 3)")
    th = np.asarray(delta_theta_rad, dtype=np.float64).reshape(-1, 3)
    t, (th,), gap, tied = _prepare(t_s, [th], gap_before, nominal_dt_s, report)
    return _with_ties(_integrate_deltatheta(q0, th, gap), report, tied), report


def integrate_zoh(t_s: np.ndarray, gyro_rad_s: np.ndarray, q0: np.ndarray = quat.IDENTITY,
                  bias_rad_s: np.ndarray | None = None) -> tuple[np.ndarray, IntegrationReport]:
    """:func:`integrate` with ``method="zoh"`` (each rate held over the step after it)."""
    return integrate(t_s, gyro_rad_s, method="zoh", q0=q0, bias_rad_s=bias_rad_s)


# ----------------------------------------------------------------------------------------------------------------
# Streaming (live view).

_KERNELS: tuple | None = None


def _streaming_kernels() -> tuple:
    """``(update, block)``: the per-sample and per-block streaming kernels as :class:`StreamingIntegrator` calls
    them (compiled entry points, see :func:`_entry_point`), found once per process."""
    global _KERNELS
    if _KERNELS is None:
        st = np.zeros(_S_SIZE)
        st[_S_LAST_T] = -math.inf
        _KERNELS = (_entry_point(_stream_update, st, 0.0, 0.0, 0.0, 0.0, False),
                    _entry_point(_stream_block, st, np.zeros(1), np.zeros((1, 3)), np.zeros(1, dtype=np.bool_),
                                 np.empty((1, 4))))
    return _KERNELS

@dataclass
class StreamingState:
    """Everything a :class:`StreamingIntegrator` needs to continue: save it, restore it, continue identically.
    Plain floats (picklable; ``dataclasses.asdict`` gives JSON)."""

    method: str
    values: tuple[float, ...]


class StreamingIntegrator:
    """Per-sample twin of :func:`integrate` for causal methods (``zoh``, ``causal4``).

    ``update(t_s, gyro_rad_s)`` takes one sample (s; rad/s, body frame) and returns ``q_ref_body`` after it, as a
    (4,) view owned by the integrator (overwritten by the next update; copy it to keep it). The first sample
    returns ``q0``. The hot path is one call of the compiled kernel's entry point (no per-call type dispatch) on a
    preallocated state vector: no array is created.
    Out-of-order, non-finite or impossible (beyond :data:`MAX_RATE_RAD_S`) samples are dropped (``dropped``;
    after an invalid one the next step is a gap), returning the current orientation; a sample at the newest
    sample's time is a zero step (``repeated``): it integrates nothing and returns the current orientation too.
    Without ``nominal_dt_s`` the nominal step is the median of the first :data:`NOMINAL_WARMUP_STEPS` steps
    (the smallest step seen until then). ``gap_before=True`` marks a counter jump.
    """

    def __init__(self, method: str = DEFAULT_STREAMING_METHOD, q0: np.ndarray = quat.IDENTITY,
                 bias_rad_s: np.ndarray | None = None, nominal_dt_s: float | None = None) -> None:
        if method not in STREAMING_METHODS:
            raise ValueError(f"streaming method must be one of {', '.join(STREAMING_METHODS)} (causal), "
                             f"got {method!r}")
        self.method = method
        st = np.zeros(_S_SIZE)
        st[_S_Q:_S_Q + 4] = quat.normalize(np.asarray(q0, dtype=np.float64).reshape(4))
        st[_S_Q_START:_S_Q_START + 4] = st[_S_Q:_S_Q + 4]
        st[_S_LAST_T] = -math.inf
        st[_S_NOMINAL] = math.inf if nominal_dt_s is None else float(nominal_dt_s)
        st[_S_FIXED] = 0.0 if nominal_dt_s is None else 1.0
        st[_S_MODE] = _MODE[method]
        if bias_rad_s is not None:
            st[_S_BIAS:_S_BIAS + 3] = np.reshape(bias_rad_s, 3)
        self._st = st
        self._q = st[_S_Q:_S_Q + 4]
        self._update, self._block = _streaming_kernels()

    @property
    def q(self) -> np.ndarray:
        """The current ``q_ref_body`` (4,) (a view: copy it to keep it)."""
        return self._q

    @property
    def bias_rad_s(self) -> tuple[float, float, float]:
        return tuple(float(x) for x in self._st[_S_BIAS:_S_BIAS + 3])

    @property
    def nominal_dt_s(self) -> float:
        return float(self._st[_S_NOMINAL])

    @property
    def steps(self) -> int:
        return int(self._st[_S_STEPS])

    @property
    def gaps(self) -> int:
        return int(self._st[_S_GAPS])

    @property
    def dropped(self) -> int:
        return int(self._st[_S_DROPPED])

    @property
    def repeated(self) -> int:
        """Samples taken at the newest sample's time: a zero step, nothing integrated (not dropped)."""
        return int(self._st[_S_REPEATED])

    def update(self, t_s: float, gyro_rad_s, gap_before: bool = False) -> np.ndarray:
        """Take one sample (``gyro_rad_s``: any 3-sequence, a numpy row or a tuple); return ``q_ref_body`` at
        ``t_s`` (the integrator's own (4,) buffer). The hot path of a per-sample live loop: one call of the compiled
        kernel, which converts the scalars itself."""
        self._update(self._st, t_s, gyro_rad_s[0], gyro_rad_s[1], gyro_rad_s[2], gap_before)
        return self._q

    def update_block(self, t_s: np.ndarray, gyro_rad_s: np.ndarray,
                     gap_before: np.ndarray | None = None) -> np.ndarray:
        """Take (n,) times and (n, 3) rates; return (n, 4) orientations after each (dropped rows repeat)."""
        t = np.ascontiguousarray(t_s, dtype=np.float64).reshape(-1)
        w = np.ascontiguousarray(gyro_rad_s, dtype=np.float64).reshape(-1, 3)
        n = len(t)
        if len(w) != n:
            raise ValueError(f"update_block: {n} times but {len(w)} rate rows")
        if gap_before is None:
            gap = np.zeros(n, dtype=np.bool_)
        else:
            gap = np.ascontiguousarray(gap_before, dtype=np.bool_).reshape(-1)
            if len(gap) != n:
                raise ValueError(f"update_block: {n} times but {len(gap)} gap_before flags")
        out = np.empty((n, 4))
        self._block(self._st, t, w, gap, out)   # every array made just above, with the entry point's types
        return out

    def new_segment(self) -> None:
        """Start a new segment (the device clock restarted): the next sample is taken whatever its time, as a
        segment's first, with the orientation held (no step is integrated onto it)."""
        self._st[_S_LAST_T] = -math.inf
        self._st[_S_N] = 0.0

    def state(self) -> StreamingState:
        """A snapshot to :meth:`restore` later."""
        return StreamingState(self.method, tuple(float(x) for x in self._st))

    def restore(self, state: StreamingState) -> None:
        """Continue from a :meth:`state` snapshot (of the same method)."""
        if state.method != self.method or len(state.values) != _S_SIZE:
            raise ValueError(f"state of a {state.method!r} integrator cannot be restored into a {self.method!r} one")
        self._st[:] = state.values
