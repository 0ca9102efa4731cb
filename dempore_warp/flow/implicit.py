"""Implicit flow step (docs/model.md §6, docs/numerics.md §2-3): fully implicit backward Euler,
Newton on (pressure, saturation) per VP, then a conservative mass update.

Unknowns per VP: gauge pressure q and liquid volume fraction s (in [0, 1]). The EOS holds by
construction, m_l = rho_l(q) s V, m_g = rho_g(max(q, q_floor)) (1 - s) V (eos.py), and the
residuals are the phase mass balances of backward Euler,
    R_phase,i = m_phase,i(q_i, s_i) - m_phase,i^n + dt * (net outflow of the phase)(q, s),
with every channel and face flux evaluated at the new state: pressures, upwind densities and
the mobility of the donor (s_up, 1 - s_up, as fluxes.py). A phase's outflow vanishes as its
donor empties, so no outflow limiter is needed and the masses stay >= 0.
Regimes: the wet flags (s >= s_wet; the runner's hysteresis keeps a VP wet until s < s_dry) are
frozen for the step; inside a step every law is continuous in (q, s): the upwind side follows
the sign of q_a - q_b at the iterate (the flux is 0 where it switches), and a meniscus carries
liquid for a drive D = q_wet - q_gas + P_c > 0, gas for an excess q_gas - q_wet - f P_c > 0, and
nothing in between (pinned); both vanish at their threshold.
Newton: the Jacobian is analytic (host, float64, scipy.sparse; the laws and their partials from
newton_laws.phase_laws in a CPU kernel, ``ImplicitSystem.channel_laws``), rows scaled by rho V,
solved by ``splu`` in COLAMD's column order, computed once per network (``lu_solve``); an
update keeps s in [0, 1] and moves q by at most half the pressure scale; a backtracking line
search on the rms residual, scaled by the compressibilities of its base point (a trial's own
scaling would reward a VP pushed to s = 1). Converged: every VP's residual, as a pressure error
(volume fraction / (s c_l + (1 - s) / p)), below ``newton_tol`` x the pressure scale, or below
the round-off floor of that residual (64 eps x its masses and the magnitudes of its fluxes: a VP
at the volume floor cannot resolve its pressure better). A residual below 100 x that tolerance
that has not halved in 3 iterations is accepted (``stalled``: round-off of the fluxes across
wide channels at a large dt). After ``max_newton`` iterations a residual below ``accept_tol``
is accepted; otherwise StepFailed (the runner halves dt). The kinks of the laws make the first
iterations hop before Newton converges, at times only after 10-30 iterations, hence
``flow.max_newton`` 25 and no early rejection.
Mass update: the fluxes at the converged state, scattered pairwise (``scatter_fluxes``: what
leaves one VP enters the other, boundary masses counted), then the EOS (``update_pressure``);
mass is conserved to round-off whatever the Newton tolerance.
``ImplicitRunner`` picks dt: a step whose largest saturation change (weighted by V_i / mean V,
capped at 1: a tiny VP may fill in one step) exceeds ds_max, or whose Newton fails, is undone and
retried at dt / 2; after a success dt grows by at most ``grow`` towards 0.9 ds_max / ds.
The alternatives measured against these choices are in docs/numerics.md §7.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import warp as wp
from scipy.sparse.linalg import splu

from .eos import update_pressure
from .explicit import FlowDiverged, mass_balance, update_masses
from .build import gas_density, liquid_density
from .fluxes import host_conductances, raw_fluxes, scatter_fluxes, zero_rates
from .newton_common import (DS_CHOP, LINE_SEARCH, MAX_NEWTON, PREDICTORS, ROUNDOFF, STALL_TOL,  # noqa: F401
                            STALL_WINDOW, StepFailed, newton_done, stalled)
from .newton_device import DeviceSteps, DeviceSystem, device_implicit_step
from .newton_laws import channel_laws, make_laws

PREDICT_MAX = 4.0  # largest dt / dt_last of the linear predictor (a step after one cut short by an output time)


class ImplicitSystem:
    """Host copies of the network geometry and the constants of the channel laws."""

    def __init__(self, m, pattern=None, orders=None):
        self.m = m
        self.ti = m.throat_i.numpy().astype(np.int64)
        self.tj = m.throat_j.numpy().astype(np.int64)
        self.th = m.throat_aperture.numpy().astype(np.float64)
        fo = m.face_open.numpy() != 0
        self.face_open = fo
        self.fp = m.face_pore.numpy().astype(np.int64)[fo]
        self.fh = m.face_aperture.numpy().astype(np.float64)[fo]
        self.tk, fk = host_conductances(m)
        self.fk = fk[fo]
        self.fq = m.face_pressure.numpy().astype(np.float64)[fo]
        self.fs = m.face_liquid_fraction.numpy().astype(np.float64)[fo]
        self.qf = m.vacuum_floor - m.p0
        self.pattern = pattern  # J's CSC structure (jacobian): the topology's, kept across geometry changes
        self.orders = {} if orders is None else orders  # lu_solve's column orders, by matrix size (the same)
        self._laws = None  # channel_laws' constants and CPU arrays, built at the first call
        self.newton_iterations = 0  # of the last implicit_step (the iterations it did, failed or not)
        self.predicted_starts = 0  # implicit_steps that started from the predicted iterate
        self.liquid_solves = 0  # Newton iterations solved on the liquid rows alone (no gas: implicit_step)

    def jacobian_pattern(self):
        """(rows, cols) of J's entries in the order implicit_step lists their values: the VP
        accumulation terms, each phase's throat terms (q then s columns), the face terms."""
        n, ti, tj, fp = self.m.n_pores, self.ti, self.tj, self.fp
        idx = np.arange(n)
        rows, cols = [idx, idx, n + idx, n + idx], [idx, n + idx, idx, n + idx]
        for r0 in (0, n):
            for var in (0, n):
                rows += [r0 + ti, r0 + ti, r0 + tj, r0 + tj]
                cols += [var + ti, var + tj, var + ti, var + tj]
        for r0 in (0, n):
            rows += [r0 + fp, r0 + fp]
            cols += [fp, n + fp]
        return np.concatenate(rows), np.concatenate(cols)

    def jacobian(self, vals):
        """J (2n x 2n, CSC) from the values of jacobian_pattern's entries, duplicates summed.
        The CSC structure and the map of each entry into it are built once per network."""
        n2 = 2 * self.m.n_pores
        if self.pattern is None:
            rows, cols = self.jacobian_pattern()
            keys, slot = np.unique(cols * n2 + rows, return_inverse=True)  # CSC order: by column, then row
            indptr = np.searchsorted(keys // n2, np.arange(n2 + 1)).astype(np.int32)
            self.pattern = (slot, (keys % n2).astype(np.int32), indptr, len(keys))
        slot, indices, indptr, nnz = self.pattern
        return sp.csc_matrix((np.bincount(slot, weights=vals, minlength=nnz), indices, indptr), shape=(n2, n2))

    def lu_solve(self, A, rhs):
        """A x = rhs by SuperLU with COLAMD's column order, computed at the first call for A's
        size and kept: A's structure is the network's (jacobian keeps explicit zeros) and COLAMD
        reads the structure alone, so A[:, order] in its natural order is factorized as
        ``splu(A, permc_spec="COLAMD")`` would (the same fill to a few entries; x the same or at
        round-off) without ordering it again (studies/lu_order). RuntimeError where A is
        singular."""
        order = self.orders.get(A.shape[0])
        if order is None:
            lu = splu(A, permc_spec="COLAMD")
            self.orders[A.shape[0]] = np.argsort(lu.perm_c)
            return lu.solve(rhs)
        y = splu(A[:, order], permc_spec="NATURAL").solve(rhs)
        x = np.empty_like(y)
        x[order] = y
        return x

    # -- densities (gauge q) and their derivatives --
    def rho_l(self, q):
        return liquid_density(self.m, self.m.p0 + q)

    def rho_g(self, q):  # at max(q, floor), as eos.py
        return gas_density(self.m, self.m.p0 + np.maximum(q, self.qf))

    def drho_g(self, q):
        return np.where(q > self.qf, 1.0, 0.0) / self.m.rt_over_m

    def channel_laws(self, q, s, wet):
        """(throats, open faces): each a list of the 10 (nc,) arrays (F_l, dF_l/dqa, dF_l/dqb,
        dF_l/dsa, dF_l/dsb, F_g, ...) of the mass rates a -> b (throat i -> j, VP -> reservoir)
        and their partials at the iterate (q, s) with the wet flags ``wet``: the device Newton's
        laws (newton_laws.phase_laws, mirroring fluxes.channel_rates) in one CPU kernel per set
        (tests/flow/test_flow_host_laws.py checks them against numpy on every branch)."""
        if self._laws is None:  # the constants, the geometry, the iterate's buffers and the launches, once
            m, cpu, f64, i32 = self.m, "cpu", wp.float64, wp.int32
            a = lambda x, dt=f64: wp.array(np.ascontiguousarray(x), dtype=dt, device=cpu)  # noqa: E731
            nt, n = len(self.ti), m.n_pores
            state = [wp.zeros(n, dtype=f64, device=cpu), wp.zeros(n, dtype=f64, device=cpu),
                     wp.zeros(n, dtype=i32, device=cpu)]
            c = make_laws(m, ROUNDOFF)
            sets = ((a(self.ti, i32), a(self.tj, i32), a(self.th), a(self.tk), a(np.zeros(nt)), a(np.zeros(nt)),
                     a(np.zeros(nt, np.int32), i32), 0),
                    (a(self.fp, i32), a(self.fp, i32), a(self.fh), a(self.fk), a(self.fq), a(self.fs),
                     a((self.fs >= m.s_wet).astype(np.int32), i32), 1))
            outs = [wp.zeros((10, len(g[0])), dtype=f64, device=cpu) for g in sets]
            cmds = [wp.launch(channel_laws, len(g[0]), inputs=[*g, c, *state], outputs=[o], device=cpu,
                              record_cmd=True) if len(g[0]) else None for g, o in zip(sets, outs)]
            self._laws = ([x.numpy() for x in state], [o.numpy() for o in outs], cmds)
        (qv, sv, wv), outs, cmds = self._laws
        qv[:], sv[:], wv[:] = q, s, wet
        for cmd in cmds:
            if cmd is not None:
                cmd.launch()
        return [list(o.copy()) for o in outs]


def _net_out(ws, Ft, Ff, n):
    """Net mass rate out of each VP: throat fluxes Ft (i -> j), face fluxes Ff (out of the VP)."""
    return (np.bincount(ws.ti, weights=Ft, minlength=n) - np.bincount(ws.tj, weights=Ft, minlength=n)
            + np.bincount(ws.fp, weights=Ff, minlength=n))


def _net_abs(ws, Ft, Ff, n):
    """Sum of the magnitudes of each VP's throat and face fluxes (the scale of its round-off)."""
    a, b = np.abs(Ft), np.abs(Ff)
    return (np.bincount(ws.ti, weights=a, minlength=n) + np.bincount(ws.tj, weights=a, minlength=n)
            + np.bincount(ws.fp, weights=b, minlength=n))


def implicit_step(m, d, dt, system=None, wet=None, newton_tol=1e-7, max_newton=MAX_NEWTON, accept_tol=0.0,
                  guess=None, predicted=None, liquid_solve=True):
    """Advance the flow by one implicit step of dt seconds (host solve; syncs). Returns the
    Newton pressure (gauge, host float64); the state's pressure is the EOS one of the updated
    masses. Raises StepFailed (state untouched) when Newton does not converge. ``guess``: Newton's
    first iterate (q, s) (host arrays; default the state's); ``predicted``: another (q, s), the
    first iterate instead where its largest residual is smaller (ImplicitRunner's predictor);
    ``system.newton_iterations`` counts the iterations taken. ``liquid_solve``: where the iterate
    holds no gas (every VP at s = 1, wet, without gas mass; every open face wet), J's gas rows
    are their diagonal alone and R_g = 0, so ds = 0 and the LU is that of the liquid rows' q
    block (n x n instead of 2n x 2n; ``system.liquid_solves`` counts them): the same update."""
    ws = system if system is not None else ImplicitSystem(m)
    n, dt = m.n_pores, float(dt)
    ti, tj, fp = ws.ti, ws.tj, ws.fp
    ml0 = d.vp_liquid_mass.numpy().astype(np.float64)
    mg0 = d.vp_gas_mass.numpy().astype(np.float64)
    q = d.vp_pressure.numpy().astype(np.float64)
    s = d.vp_saturation.numpy().astype(np.float64)
    V = d.vp_volume.numpy().astype(np.float64)
    wet = s >= m.s_wet if wet is None else np.asarray(wet, dtype=bool)
    if guess is not None:
        q, s = np.asarray(guess[0], dtype=np.float64), np.asarray(guess[1], dtype=np.float64)
    f_wet = ws.fs >= m.s_wet
    no_gas_in = bool(liquid_solve) and bool(np.all(f_wet)) and bool(np.all(mg0 == 0.0))
    scale_l = 1.0 / (m.rho0 * V)
    scale_g = 1.0 / (((m.p0 + 0.0) / m.rt_over_m) * V)
    dq_max = 0.5 * (m.p0 + float(np.max(np.abs(q))) + (float(np.max(np.abs(ws.fq))) if len(ws.fq) else 0.0))

    def evaluate(q, s):
        lt, lf = ws.channel_laws(q, s, wet)
        rl, rg = ws.rho_l(q), ws.rho_g(q)
        Rl = (rl * s * V - ml0 + dt * _net_out(ws, lt[0], lf[0], n)) * scale_l
        Rg = (rg * (1.0 - s) * V - mg0 + dt * _net_out(ws, lt[5], lf[5], n)) * scale_g
        # the round-off floor of each residual: its masses and its channel fluxes carry ~eps relative
        # error, which a VP of tiny V (the volume floor) turns into a large pressure error
        Nl = ROUNDOFF * (rl * s * V + ml0 + dt * _net_abs(ws, lt[0], lf[0], n)) * scale_l
        Ng = ROUNDOFF * (rg * (1.0 - s) * V + mg0 + dt * _net_abs(ws, lt[5], lf[5], n)) * scale_g
        return lt, lf, Rl, Rg, rl, rg, np.maximum(Nl, Ng)

    def compress(q, s):
        s = np.clip(s, 0.0, 1.0)
        return m.c_l * s + (1.0 - s) / np.maximum(m.p0 + q, m.vacuum_floor)

    def norm(Rl, Rg, C, noise=None):
        """(largest, rms) residual as a pressure error (Pa): volume fraction / compressibility C.
        With ``noise`` (the residuals' round-off floor), the largest is of what exceeds it."""
        if n == 0:
            return 0.0, 0.0
        e = np.maximum(np.abs(Rl), np.abs(Rg)) / C
        big = e if noise is None else np.maximum(e - noise / C, 0.0)
        return float(np.max(big)), float(np.sqrt(np.mean(e * e)))

    lt, lf, Rl, Rg, rl, rg, noise = evaluate(q, s)
    err, l2 = norm(Rl, Rg, compress(q, s), noise)
    if predicted is not None:
        qp, sp_ = np.asarray(predicted[0], dtype=np.float64), np.asarray(predicted[1], dtype=np.float64)
        cand = evaluate(qp, sp_)
        err_p, l2_p = norm(cand[2], cand[3], compress(qp, sp_), cand[6])
        if err_p < err:
            q, s, (lt, lf, Rl, Rg, rl, rg, noise), err, l2 = qp, sp_, cand, err_p, l2_p
            ws.predicted_starts += 1
    tol = newton_tol * (m.p0 + float(np.max(np.abs(q))) if n else m.p0)
    history = [err]
    for it in range(max_newton + 1):
        ws.newton_iterations = it  # so far (also when StepFailed leaves the loop)
        if newton_done(it, history, tol, max_newton, accept_tol,
                       lambda: int(np.argmax(np.maximum(np.abs(Rl), np.abs(Rg))))):
            break
        # unknowns: q (0..n-1), s (n..2n-1); rows: liquid (0..n-1), gas (n..2n-1); the order of
        # the blocks is that of ImplicitSystem.jacobian_pattern
        vals = [m.c_l * rl * s * V * scale_l, rl * V * scale_l, ws.drho_g(q) * (1.0 - s) * V * scale_g,
                -rg * V * scale_g]
        for ph, off, sc in ((lt, 0, scale_l), (lt, 5, scale_g)):
            _, dqa, dqb, dsa, dsb = ph[off:off + 5]
            for a, b in ((dqa, dqb), (dsa, dsb)):
                # row i: +dt dF; row j: -dt dF; columns i (side a), j (side b)
                vals += [dt * a * sc[ti], dt * b * sc[ti], -dt * a * sc[tj], -dt * b * sc[tj]]
        for off, sc in ((0, scale_l), (5, scale_g)):
            _, dqa, _, dsa, _ = lf[off:off + 5]
            vals += [dt * dqa * sc[fp], dt * dsa * sc[fp]]
        J = ws.jacobian(np.concatenate(vals))
        liquid = no_gas_in and bool(np.all(wet)) and bool(np.all(s == 1.0))
        try:
            if liquid:
                dx = np.concatenate([ws.lu_solve(J[:n, :n].tocsc(), -Rl), np.zeros(n)])
                ws.liquid_solves += 1
            else:
                dx = ws.lu_solve(J, -np.concatenate([Rl, Rg]))
        except RuntimeError as exc:  # singular
            raise StepFailed(f"Newton: singular Jacobian ({exc})") from None
        if not np.all(np.isfinite(dx)):
            raise StepFailed("Newton: non-finite update")
        dq = np.clip(dx[:n], -dq_max, dq_max)
        ds = np.clip(dx[n:], -DS_CHOP, DS_CHOP)
        lam = 1.0
        C0 = compress(q, s)  # the line search's merit keeps the scaling of its base point
        _, l2 = norm(Rl, Rg, C0)
        for _ls in range(LINE_SEARCH):
            qt, st = q + lam * dq, np.clip(s + lam * ds, 0.0, 1.0)
            trial = evaluate(qt, st)
            _, l2_t = norm(trial[2], trial[3], C0)
            if l2_t < l2 or _ls == LINE_SEARCH - 1:
                break
            lam *= 0.5
        q, s = qt, st
        lt, lf, Rl, Rg, rl, rg, noise = trial
        err, l2 = norm(Rl, Rg, compress(q, s), noise)
        history.append(err)
    # conservative mass update from the fluxes at the converged state
    dtype = m.precision.np_dtype
    fl_full = np.zeros(m.n_faces)
    fg_full = np.zeros(m.n_faces)
    fl_full[ws.face_open], fg_full[ws.face_open] = lf[0], lf[5]
    wp.launch(zero_rates, n, outputs=[d.rate_liquid, d.rate_gas, d.out_liquid, d.out_gas], device=m.device)
    d.alpha_liquid.fill_(1.0)
    d.alpha_gas.fill_(1.0)
    if m.n_throats:
        d.throat_flux_liquid.assign(lt[0].astype(dtype))
        d.throat_flux_gas.assign(lt[5].astype(dtype))
    if m.n_faces:
        d.face_flux_liquid.assign(fl_full.astype(dtype))
        d.face_flux_gas.assign(fg_full.astype(dtype))
    scatter_fluxes(m, d, dt)
    wp.launch(update_masses, n, inputs=[m.precision.s(dt), d.rate_liquid, d.rate_gas],
              outputs=[d.vp_liquid_mass, d.vp_gas_mass, d.clipped_mass], device=m.device)
    d.vp_pressure.assign(q.astype(dtype))  # Newton guess for the EOS
    update_pressure(m, d)
    d.step += 1
    d.time += dt
    return q


LINEAR_SOLVERS = ("direct", "iterative")
AUTO_ITERATIVE_MIN_VPS = 20_000  # linear_solver auto: iterative from this many VPs


def pick_linear_solver(choice, m):
    """``auto``: the device Newton (BiCGSTAB + the flow's preconditioner) for networks of
    AUTO_ITERATIVE_MIN_VPS VPs or more, on cuda and on the CPU, else the host LU (below that
    size the LU is a few ms, and BiCGSTAB with block Jacobi can stall on the contrast of a
    steady saturated network, costing a host fallback anyway; docs/numerics.md §4)."""
    if choice != "auto":
        return choice
    return "iterative" if m.n_pores >= AUTO_ITERATIVE_MIN_VPS else "direct"


def pick_predictor(choice, linear_solver):
    """``auto``: linear with the iterative solver (the large networks, whose slow modes carry a
    step's change into the next), none with the host LU (the paper's 870-VP networks, where the
    stiff modes relax within a step; it also keeps their calibrated Newton paths:
    docs/numerics.md §3)."""
    if choice not in PREDICTORS:
        raise ValueError(f"predictor must be one of {PREDICTORS}, got {choice!r}")
    if choice != "auto":
        return choice
    return "linear" if linear_solver == "iterative" else "none"


class ImplicitRunner:
    """Advance the implicit flow to a target time with dt limited by the saturation change.

    ``advance(t_end)`` returns the number of accepted steps; ``steps`` / ``retries`` count all
    accepted / rejected steps so far; ``dt`` is the next trial step. Wet flags with hysteresis
    (module doc): a VP becomes wet at s >= s_wet and stays wet until s < s_dry.
    ``linear_solver``: "direct" (Newton on the host, sparse LU, this module), "iterative"
    (Newton on the flow's device, BiCGSTAB with ``preconditioner`` amg or jacobi:
    newton_device.py; the step's
    undo, saturation check and wet flags then stay on the device too) or "auto"
    (``pick_linear_solver``).
    ``warm_start``: where a VP's flags return to those of two steps back (W_k+1 = W_k-1 != W_k:
    a pair whose flags swap every step, docs/numerics.md §2), Newton starts there from that VP's state at
    the start of step k, which is close to where it ends: the swapped state of the step before.
    The flags, laws and tolerance are unchanged, so the step ends at the same solution to
    Newton's tolerance, from a start far closer than the swapped state.
    ``predictor``: Newton's first pressure, "linear": extrapolated in time from the last accepted
    step, q + min(dt / dt_last, PREDICT_MAX) (q - q_last_start), at the VPs whose wet flag held
    over that step (the others, and s, start from the state), where that start's largest
    residual is below the state's (a mode that relaxed within the last step would be pushed
    past its end: a steady network); "none": the state; "auto":
    linear with the iterative solver, none with the host LU (``pick_predictor``). Same laws and
    tolerance: the step ends at the same solution to Newton's tolerance, from a closer start
    where the transient is smooth over a step (module doc).
    """

    def __init__(self, m, d, dt_max, ds_max=0.05, dt_init=None, dt_min=1e-15, grow=2.0, s_dry=0.99,
                 max_newton=MAX_NEWTON, newton_tol=1e-7, accept_tol=1e3, linear_solver="direct", linear_tol=1e-6,
                 linear_maxiter=500, preconditioner="amg", warm_start=True, amg_precision="float32",
                 predictor="auto", liquid_solve=True):
        if not 0.0 < s_dry <= m.s_wet:
            raise ValueError(f"s_dry must be in (0, s_wet = {m.s_wet:g}], got {s_dry!r}")
        linear_solver = pick_linear_solver(linear_solver, m)
        if linear_solver not in LINEAR_SOLVERS:
            raise ValueError(f"linear_solver must be one of {LINEAR_SOLVERS + ('auto',)}, got {linear_solver!r}")
        self.s_dry, self.max_newton, self.newton_tol = float(s_dry), int(max_newton), float(newton_tol)
        self.accept_tol = float(accept_tol)
        self.m, self.d = m, d
        self.dt_max, self.ds_max, self.dt_min, self.grow = float(dt_max), float(ds_max), float(dt_min), float(grow)
        self.dt = float(dt_init) if dt_init is not None else self.dt_max
        self.linear_solver, self.linear_tol, self.linear_maxiter = linear_solver, float(linear_tol), int(linear_maxiter)
        self.preconditioner, self.amg_precision, self.liquid_solve = preconditioner, amg_precision, bool(liquid_solve)
        self.iterative = linear_solver == "iterative"
        self.predictor = pick_predictor(predictor, linear_solver)
        self.last_dt = None  # dt of the last accepted step (the predictor's; checkpoints keep it)
        V = d.vp_volume.numpy().astype(np.float64)
        self.weight = np.minimum(V / V.mean(), 1.0) if len(V) else V
        self.steps = 0
        self.retries = 0
        self.newton_iterations = 0  # of every trial step
        self.warm_start = bool(warm_start)
        self._history = None  # host LU: (flags of step k-1, of step k, q and s at step k's start)
        self.last_failure = ""
        self._rejected = False
        wet = d.vp_saturation.numpy().astype(np.float64) >= m.s_wet
        if self.iterative:
            self._dev = DeviceSteps(m, d, self.weight, wet)
        else:
            self._wet = wet
        self.system = None
        self.refresh_geometry()

    def refresh_geometry(self):
        """The model's V, h, L changed in place (coupling): rebuild the Newton's system."""
        if self.iterative and self.system is not None:
            self.system.refresh_geometry()  # same network: J's topology and the solver are kept
        elif self.iterative:
            self.system = DeviceSystem(self.m, newton_tol=self.newton_tol, linear_tol=self.linear_tol,
                                       linear_maxiter=self.linear_maxiter, preconditioner=self.preconditioner,
                                       amg_precision=self.amg_precision, liquid_solve=self.liquid_solve)
        else:
            old = self.system
            self.system = ImplicitSystem(self.m, pattern=old.pattern if old is not None else None,
                                         orders=old.orders if old is not None else None)

    @property
    def wet(self):
        """Wet flags (host bool copy; checkpoints save and restore them)."""
        return self._dev.wet.numpy() != 0 if self.iterative else self._wet

    @wet.setter
    def wet(self, flags):
        if self.iterative:
            self._dev.wet.assign(np.asarray(flags).astype(np.int32))
        else:
            self._wet = np.asarray(flags, dtype=bool)

    @property
    def linear_iterations(self):
        """Iterations of the iterative linear solver so far (0 with the direct one)."""
        return self.system.linear_iterations if self.iterative else 0

    def _save(self):
        d = self.d
        return [(a, a.numpy().copy()) for a in (d.vp_liquid_mass, d.vp_gas_mass, d.vp_pressure, d.vp_saturation,
                                                 d.boundary_mass, d.clipped_mass)], d.step, d.time

    def _restore(self, saved):
        arrays, self.d.step, self.d.time = saved
        for a, v in arrays:
            a.assign(v)

    def _trial(self, dt):
        """Take the Newton step; returns (ds, finite) or raises StepFailed (state untouched)."""
        opts = dict(newton_tol=self.newton_tol, max_newton=self.max_newton, accept_tol=self.accept_tol)
        if self.iterative:
            try:
                device_implicit_step(self.m, self.d, dt, self.system, self._dev.wet,
                                     warm=self._dev.warm_arrays() if self.warm_start else None,
                                     predict=self._dev.predict_arrays(self._predict_ratio(dt)), **opts)
            finally:
                self.newton_iterations += self.system.newton_iterations
            return self._dev.change()
        s0 = self._saved[0][3][1].astype(np.float64)
        guess, predicted = self._guess(s0, dt)
        try:
            implicit_step(self.m, self.d, dt, self.system, wet=self._wet, guess=guess, predicted=predicted,
                          liquid_solve=self.liquid_solve, **opts)
        finally:
            self.newton_iterations += self.system.newton_iterations
        s1 = self.d.vp_saturation.numpy().astype(np.float64)
        ds = float(np.max(np.abs(s1 - s0) * self.weight)) if len(s1) else 0.0
        return ds, bool(np.all(np.isfinite(self.d.vp_pressure.numpy())))

    def step(self, dt):
        """One trial step of dt with the saturation check; returns (accepted, ds)."""
        dev = self._dev if self.iterative else None
        self._saved = dev.save() if dev else self._save()
        try:
            ds, finite = self._trial(dt)
        except StepFailed as exc:
            self.last_failure = str(exc)
            return False, float("inf")
        ok = finite and (ds <= self.ds_max or dt <= self.dt_min)
        if not finite:
            self.last_failure = "non-finite pressure"
        elif not ok:
            self.last_failure = f"saturation change {ds:.3g} > ds_max {self.ds_max:g}"
        if not ok and dev:
            dev.restore(self._saved)
        elif not ok:
            self._restore(self._saved)
        elif dev:
            dev.remember()
            dev.update_wet(self.s_dry)
        else:
            s1 = self.d.vp_saturation.numpy().astype(np.float64)
            arrays = self._saved[0]
            self._history = (None if self._history is None else self._history[1], self._wet.copy(),
                             arrays[2][1].astype(np.float64), arrays[3][1].astype(np.float64))
            self._wet = (s1 >= self.m.s_wet) | (self._wet & (s1 >= self.s_dry))
        if ok:
            self.last_dt = float(dt)
        return bool(ok), ds

    def _predict_ratio(self, dt):
        """dt / dt_last of the linear predictor (capped), or None (no predictor, or no step yet)."""
        if self.predictor != "linear" or not self.last_dt:
            return None
        return min(float(dt) / self.last_dt, PREDICT_MAX)

    def _guess(self, s0, dt):
        """Newton's first iterates for the host step: (the state with the warm start, or None:
        the state; the predictor's, or None)."""
        h = self._history
        if h is None:
            return None, None
        ratio = self._predict_ratio(dt)
        back = (h[0] == self._wet) & (h[1] != self._wet) if self.warm_start and h[0] is not None else None
        q = self._saved[0][2][1].astype(np.float64)
        s = s0.copy()
        guess = None
        if back is not None and back.any():
            q[back], s[back] = h[2][back], h[3][back]
            guess = q, s
        if ratio is None:
            return guess, None
        held = h[1] == self._wet
        qp = q.copy()
        qp[held] += ratio * (q[held] - h[2][held])
        return guess, (qp, s)

    @property
    def warm_history(self):
        """What the warm start remembers (host arrays; checkpoints save and restore it)."""
        if self.iterative:
            return self._dev.history()
        return self._history

    @warm_history.setter
    def warm_history(self, h):
        if self.iterative:
            self._dev.set_history(h)
        else:
            self._history = None if h is None else tuple(None if a is None else np.asarray(a) for a in h)

    def advance(self, t_end, callback=None):
        """Advance to t_end; callback() (if given) is called after every trial step (progress)."""
        d, taken = self.d, 0
        t_end = float(t_end)
        while t_end - d.time > 1e-12 * max(abs(t_end), 1e-300):
            dt = min(self.dt, self.dt_max, t_end - d.time)
            ok, ds = self.step(dt)
            if callback is not None:
                callback()
            if not ok:
                if dt <= self.dt_min:
                    raise FlowDiverged(f"implicit flow: step {d.step} at t = {d.time:.6g} s fails even at "
                                       f"dt_min = {self.dt_min:g} s ({self.last_failure})")
                self.retries += 1
                self.dt = max(0.5 * dt, self.dt_min)
                self._rejected = True
                continue
            taken += 1
            self.steps += 1
            fac = self.grow if ds <= 0.0 else float(np.clip(0.9 * self.ds_max / ds, 0.5, self.grow))
            if self._rejected:  # no growth right after a rejection
                fac, self._rejected = min(fac, 1.0), False
            if dt >= self.dt or fac < 1.0:  # a step cut short by t_end does not grow dt
                self.dt = min(self.dt_max, dt * fac)
        return taken

    def face_rates(self):
        """(liquid, gas) kg/s out of each VP through each face, from the current state (raw)."""
        raw_fluxes(self.m, self.d)
        return self.d.face_flux_liquid.numpy().copy(), self.d.face_flux_gas.numpy().copy()

    def throat_rates(self):
        raw_fluxes(self.m, self.d)
        return self.d.throat_flux_liquid.numpy().copy(), self.d.throat_flux_gas.numpy().copy()

    def step_rates(self):
        """(throat liquid, throat gas, face liquid, face gas) kg/s of the last step: the fluxes its
        conservative mass update applied, at Newton's converged state. The raw fluxes of the
        state after the step (``face_rates``) differ from them by Newton's residual times the
        conductances, which across wide channels (h ~ 0.1 mm at ch = 20) outweighs the whole
        flow: use these for the rates the run actually had."""
        return self.d.flux_rates()

    def mass_balance(self):
        return mass_balance(self.m, self.d)
