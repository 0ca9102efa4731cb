"""Implicit flow step (MODEL.md 6): backward Euler in pressure, then a conservative mass update.

One step of dt, from the state (q^n gauge pressure, s^n clipped saturation, masses):
1. Linearisation (host, float64). Per VP the compressibility-volume
       C_i = c_l V_l + V_g / p_abs = -dV_EOS/dq   (exact derivative of the EOS volume function
   m_l / rho_l(q) + m_g / rho_g(q) at q^n; equals V * (s c_l + (1 - s) / p) of ``stable_dt``
   with the unclipped volume fraction s). Per channel and phase the rules of fluxes.py are
   evaluated once at (q^n, s^n) and frozen for the step as
       M_phase = A_phase * (q_a - q_b + c_phase),
   A = rho(upwind side at q^n) * k * mobility / mu (k = h^3 t_z / (12 L)), c the capillary or
   entry-pressure offset (+-P_c, +-entry * P_c, or 0), and the regime (which phases flow, upwind
   side) fixed. Meniscus fluxes keep their sign constraint (a meniscus never flows backwards:
   a reversed flux is set to 0, the pinned state).
2. Pressure system: volume balance of VP i,
       (C_i / dt) (q_i - q_i^n) = sum_channels sum_phase (net mass rate in) / rho_phase(q_i^n),
   reservoirs as Dirichlet values (gauge), solved with scipy.sparse.linalg.spsolve. The sparse
   pattern (one diagonal per VP, four entries per throat, one per face) is built once per
   network; each step only refills the values.
3. Mass update: the frozen fluxes at q^{n+1} (same upwind densities), the outflow limiter,
   then pass 2 of explicit.py (``scatter_fluxes``: pairwise add/subtract, boundary masses),
   ``update_masses`` and the EOS (``update_pressure``, Newton guess q^{n+1}). The EOS pressure,
   not the solve's, is the state.
   Limiter: alpha = min(1, m_avail / (dt * out)) per donor VP and phase, as explicit.py, with
   m_avail = m (``limiter="explicit"``: explicit.py's rule exactly) or, by default
   (``limiter="inflow"``), m + dt * (limited inflow this step). The explicit rule ignores
   inflow, which would throttle a steady through-flow once dt exceeds a VP's residence time
   (the point of the implicit scheme). The inflow-aware alphas are found by a monotone fixed
   point (alpha^0 = the explicit alphas, alpha^{k+1} from the inflow limited by alpha^k; see
   'Limiter sweeps' below); any round-off negative
   left is clamped and counted in ``clipped_mass`` by ``update_masses``, so the balance stays
   exact.
4. ``ImplicitRunner`` picks dt: a step whose max |s^{n+1} - s^n| exceeds ds_max (or whose
   pressure is non-finite) is undone and retried with dt / 2; after a success dt grows by at
   most ``grow`` towards 0.9 ds_max / ds, capped by dt_max.

Named choices of the Newton solve and the runner (each a parameter; defaults in brackets):
- Upwinding at the iterate (``implicit_step(upwind="iterate")``; "frozen" = the former rule of
  step 1, upwind side fixed at q^n). For the both-wet and the neither-wet regimes the coefficient
  of each throat / face is built for both upwind sides at the start of the step (densities and
  s_up of that side at (q^n, s^n)), and the side of higher pressure at the Newton iterate picks
  one: the flux stays continuous (zero at equal pressures) and a flow that reverses in the step
  uses the mobility of its real donor. After ``UPWIND_ITERS`` [3] iterations the sides are frozen
  at the iterate (no flip-flop). Regimes (wet flags, meniscus direction) stay frozen at q^n.
- Wet / dry hysteresis (``ImplicitRunner(s_dry=0.99)``): the runner keeps a wet flag per VP
  (``ImplicitRunner.wet``, restored with a rejected step); a VP becomes wet at s >= s_wet and
  stays wet until s < s_dry. ``s_dry = s_wet`` is the plain rule of fluxes.py (explicit scheme,
  unchanged). Reservoirs use their liquid fraction >= s_wet as before.
- Limiter sweeps (``max_alpha_iter`` [10]): the inflow-aware alphas start from the explicit ones
  (inflow from VPs ignored) and rise monotonically towards the fixed point, so every iterate is
  safe (a donor never goes negative) and the sweeps may be capped.
- Newton acceptance (``ImplicitRunner(max_newton=8, pressure_tol=1e3)``): Newton stops when the
  residual is below ``newton_tol`` x pressure scale; at the last iteration, or when the update
  stalls, the step is accepted only if the largest residual, as a pressure error |R| / C (Pa), is
  below ``pressure_tol``, else StepFailed (dt / 2). The mass update is conservative regardless and
  the EOS gives the state pressure, so an accepted residual only shifts that VP's pressure by at
  most ``pressure_tol``. (A stalled update used to count as converged whatever the residual, which
  could leave GPa pressures in a liquid VP.) Without ``pressure_tol`` (direct calls) the former
  rules apply.
- Jacobian of a limited donor (``JAC_EPS`` [1e-3]): a donor VP whose phase is limited (alpha < 1)
  gives what it holds whatever its pressure, so its outflow derivative is scaled by JAC_EPS.
- Every VP's Newton update is clipped to half the pressure scale (no wild overshoot of a stiff
  liquid VP). Tried and dropped (no gain on the sorptivity run): a donor keeping a speck of gas,
  accepting a VP on its volume error.
- Line search: the rms pressure residual of the trial is scaled by the compressibilities of the
  base point (fixed scaling), at most ``LINE_SEARCH`` [4] trials.

Known weakness (issue 3, open): on a real network in the imbibition regime Newton still fails in
wet clusters next to menisci (nearly incompressible liquid VPs whose regimes / limiters switch
within the step); the runner halves dt and dt stays ~1e-4 ... 1e-3 s.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import warp as wp
from scipy.sparse.linalg import splu

from .eos import update_pressure
from .explicit import mass_balance, update_masses
from .fluxes import raw_fluxes, scatter_fluxes, zero_rates


class ImplicitSystem:
    """Host copies of the network geometry and the sparse pattern of the pressure system."""

    def __init__(self, m):
        self.m = m
        n = m.n_pores
        self.ti = m.throat_i.numpy().astype(np.int64)
        self.tj = m.throat_j.numpy().astype(np.int64)
        h = m.throat_aperture.numpy().astype(np.float64)
        self.th = h
        self.tk = h ** 3 * m.depth / (12.0 * m.throat_length.numpy().astype(np.float64))
        fo = m.face_open.numpy() != 0
        self.fp = m.face_pore.numpy().astype(np.int64)[fo]
        fh = m.face_aperture.numpy().astype(np.float64)[fo]
        self.fh = fh
        self.fk = fh ** 3 * m.depth / (12.0 * m.face_length.numpy().astype(np.float64)[fo])
        self.fq = m.face_pressure.numpy().astype(np.float64)[fo]
        self.fs = m.face_liquid_fraction.numpy().astype(np.float64)[fo]
        self.face_open = fo
        diag = np.arange(n, dtype=np.int64)
        rows = np.concatenate([diag, self.ti, self.ti, self.tj, self.tj, self.fp])
        cols = np.concatenate([diag, self.ti, self.tj, self.tj, self.ti, self.fp])
        A = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
        A.sum_duplicates()
        A.sort_indices()
        keys = np.repeat(np.arange(n, dtype=np.int64), np.diff(A.indptr)) * n + A.indices
        self.pos = np.searchsorted(keys, rows * n + cols)
        self.A = A
        self.idx_out = np.concatenate([self.ti, self.tj, self.fp])  # donors of +Mt, -Mt, +Mf
        self.idx_in = np.concatenate([self.tj, self.ti])  # receivers of +Mt, -Mt
        self.idx_net = np.concatenate([self.tj, self.ti, self.fp])  # net inflow: +Mt, -Mt, -Mf
        self.pc_coef = m.pc_prefactor * 4.0 * m.sigma * m.cos_theta

    # -- densities (gauge q) --
    def rho_l(self, q):
        return self.m.rho0 * np.exp(self.m.c_l * q)

    def rho_g(self, q):
        return (self.m.p0 + q) / self.m.rt_over_m

    def linearise(self, pa, sa, pb, sb, h, k, outside, wa=None, wb=None, up=None):
        """Frozen (A_l, c_l, sign_l, A_g, c_g, sign_g): M = A (q_a - q_b + c); sign != 0: the
        flux must satisfy M * sign >= 0 (meniscus), else it is pinned (0). Mirrors channel_rates.
        wa, wb: wet flags of the sides (default s >= s_wet; the runner passes its hysteresis flags).
        up: force the upwind side (True: a) instead of the side of higher pressure."""
        m = self.m
        wa = sa >= m.s_wet if wa is None else np.asarray(wa, dtype=bool)
        wb = sb >= m.s_wet if wb is None else np.asarray(wb, dtype=bool)
        both, men, none = wa & wb, wa ^ wb, ~wa & ~wb
        up_a = pa - pb >= 0.0 if up is None else np.broadcast_to(np.asarray(up, dtype=bool), pa.shape)
        q_up = np.where(up_a, pa, pb)
        s_up = np.where(up_a, sa, sb)
        z = np.zeros_like(pa)
        Al = np.where(both, self.rho_l(q_up) * k / m.mu_l, z)
        Al = np.where(none, self.rho_l(q_up) * k * s_up / m.mu_l, Al)
        Ag = np.where(none, self.rho_g(q_up) * k * (1.0 - s_up) / m.mu_g, z)
        pc = self.pc_coef / h
        sign = np.where(wa, 1.0, -1.0)
        p_wet = np.where(wa, pa, pb)
        p_gas = np.where(wa, pb, pa)
        pull = np.where(wa & outside, 0.0, pc)
        drive = p_wet - p_gas + pull
        liq = men & (drive > 0.0)
        Al = np.where(liq, self.rho_l(p_wet) * k / m.mu_l, Al)
        cl = np.where(liq, sign * pull, z)
        sl = np.where(liq, sign, z)
        gas = men & ~(drive > 0.0) & (p_gas - p_wet - m.gas_entry_factor * pc > 0.0)
        Ag = np.where(gas, self.rho_g(p_gas) * k / m.mu_g, Ag)
        cg = np.where(gas, sign * m.gas_entry_factor * pc, z)
        sg = np.where(gas, -sign, z)
        return Al, cl, sl, Ag, cg, sg


def _constrain(M, sign):
    return np.where(sign * M < 0.0, 0.0, M)


def _alpha(mass, out, inflow, dt):
    need = dt * out
    avail = np.maximum(mass + dt * inflow, 0.0)
    a = np.ones_like(mass)
    sel = need > avail
    a[sel] = avail[sel] / need[sel]
    return a


LINE_SEARCH = 4
PRESSURE_TOL = 1e3
UPWIND_ITERS = 3
JAC_EPS = 1e-3


class FlowDiverged(RuntimeError):
    """The flow cannot be advanced: names the step, the time and the cause."""


class StepFailed(Exception):
    """An implicit step that cannot be taken at this dt (the runner retries with a smaller one)."""


def _sum_at(idx, w, n):
    return np.bincount(idx, weights=w, minlength=n).astype(np.float64, copy=False)


def _net(ws, Mt, Mf, n):
    """Net mass rate into each VP of throat fluxes Mt (i -> j) and face fluxes Mf (out of the VP)."""
    return np.bincount(ws.idx_net, weights=np.concatenate([Mt, -Mt, -Mf]), minlength=n)


def _phase_rates(ws, lin_t, lin_f, q, n):
    """Frozen-law mass rates at gauge pressures q, per phase: (throat fluxes, face fluxes,
    net inflow per VP, active throats, active faces); a meniscus flux of the wrong sign is 0."""
    out = []
    ti, tj, fp = ws.ti, ws.tj, ws.fp
    for A_t, c_t, s_t, A_f, c_f, s_f in ((lin_t[0], lin_t[1], lin_t[2], lin_f[0], lin_f[1], lin_f[2]),
                                         (lin_t[3], lin_t[4], lin_t[5], lin_f[3], lin_f[4], lin_f[5])):
        Mt = A_t * (q[ti] - q[tj] + c_t)
        Mf = A_f * (q[fp] - ws.fq + c_f)
        act_t = ~(s_t * Mt < 0.0)
        act_f = ~(s_f * Mf < 0.0)
        Mt = np.where(act_t, Mt, 0.0)
        Mf = np.where(act_f, Mf, 0.0)
        net = _net(ws, Mt, Mf, n)
        out.append((Mt, Mf, net, act_t, act_f))
    return out


def _limit(ws, mass, Mt, Mf, dt, n, limiter, max_iter):
    """Outflow limiter per donor VP of one phase: (alpha, unlimited outflow sum), see the module doc.
    The inflow-aware alphas iterate upwards from the explicit ones (inflow from VPs ignored): each
    iterate is safe (the inflow it assumed is at most the inflow it gets), so the iteration may
    stop after ``max_iter`` sweeps without any donor going negative."""
    Mtp, Mtn, Mfp = np.maximum(Mt, 0.0), np.maximum(-Mt, 0.0), np.maximum(Mf, 0.0)
    out = np.bincount(ws.idx_out, weights=np.concatenate([Mtp, Mtn, Mfp]), minlength=n)
    if limiter == "explicit":
        return _alpha(mass, out, np.zeros(n), dt), out
    res_in = _sum_at(ws.fp, np.maximum(-Mf, 0.0), n)
    a = _alpha(mass, out, res_in, dt)
    if np.all(a == 1.0):
        return a, out
    ti, tj = ws.ti, ws.tj
    wt = np.concatenate([Mtp, Mtn])
    for _ in range(max_iter):
        inflow = res_in + np.bincount(ws.idx_in, weights=wt * np.concatenate([a[ti], a[tj]]), minlength=n)
        a_new = _alpha(mass, out, inflow, dt)
        if np.array_equal(a_new, a):
            break
        a = a_new
    return a, out


def implicit_step(m, d, dt, system=None, limiter="inflow", max_alpha_iter=10, newton_tol=1e-7,
                  max_newton=30, accept_unconverged=False, wet=None, accept_pressure_tol=None, upwind="iterate"):
    """Advance the flow by one implicit step of dt seconds (host solve; syncs). Returns q^{n+1}
    of the Newton solve (gauge, host float64); the state's pressure is the EOS one. Raises
    StepFailed (state untouched) when Newton does not converge or a phase mass would go negative."""
    ws = system if system is not None else ImplicitSystem(m)
    n, dt = m.n_pores, float(dt)
    dtype = m.precision.np_dtype
    ml = d.vp_liquid_mass.numpy().astype(np.float64)
    mg = d.vp_gas_mass.numpy().astype(np.float64)
    q0 = d.vp_pressure.numpy().astype(np.float64)
    s = d.vp_saturation.numpy().astype(np.float64)
    V = d.vp_volume.numpy().astype(np.float64)
    ti, tj, fp = ws.ti, ws.tj, ws.fp
    # 1. frozen channel laws at (q^n, s^n)
    wet = s >= m.s_wet if wet is None else np.asarray(wet, dtype=bool)
    targs = (q0[ti], s[ti], q0[tj], s[tj], ws.th, ws.tk, False, wet[ti], wet[tj])
    fargs = (q0[fp], s[fp], ws.fq, ws.fs, ws.fh, ws.fk, True, wet[fp], ws.fs >= m.s_wet)
    if upwind == "iterate":  # both upwind choices, picked by the sign of q_a - q_b at the iterate
        tl2 = (ws.linearise(*targs, up=True), ws.linearise(*targs, up=False))
        fl2 = (ws.linearise(*fargs, up=True), ws.linearise(*fargs, up=False))
    elif upwind == "frozen":
        tl0, fl0 = ws.linearise(*targs), ws.linearise(*fargs)
    else:
        raise ValueError(f"upwind must be 'iterate' or 'frozen', got {upwind!r}")

    fix = []  # upwind sides frozen at the iterate after UPWIND_ITERS Newton iterations (no flip-flop)

    def laws(q):
        if upwind == "frozen":
            return tl0, fl0
        ua, ub = fix if fix else (q[ti] - q[tj] >= 0.0, q[fp] - ws.fq >= 0.0)
        return (tuple(np.where(ua, x, y) for x, y in zip(*tl2)),
                tuple(np.where(ub, x, y) for x, y in zip(*fl2)))
    # 2. Newton on the EOS volume residual R(q) = m_l(q)/rho_l(q) + m_g(q)/rho_g(q) - V with
    #    m(q) = m^n + dt * net inflow(q): backward Euler in pressure with the true EOS.
    q = q0.copy()
    A = ws.A
    last_dq = np.inf
    dq_max = 0.5 * (m.p0 + float(np.max(np.abs(q0))) + (float(np.max(np.abs(ws.fq))) if len(ws.fq) else 0.0))
    cref = m.c_l * V  # pressure scale of a residual: a liquid-full VP's compressibility

    def residual(q):
        for _pass in range(2):  # a liquid in tension that receives gas restarts at the vacuum floor
            phases = []
            tl, fl = laws(q)
            for mass, (Mt, Mf, _, act_t, act_f) in zip((ml, mg), _phase_rates(ws, tl, fl, q, n)):
                a, out = _limit(ws, mass, Mt, Mf, dt, n, limiter, max_alpha_iter)
                ft = np.where(act_t, np.where(Mt > 0.0, a[ti], a[tj]), 0.0)  # applied / raw
                ff = np.where(act_f, np.where(Mf > 0.0, a[fp], 1.0), 0.0)
                Mt, Mf = Mt * ft, Mf * ff
                net = _net(ws, Mt, Mf, n)
                phases.append((Mt, Mf, np.maximum(mass + dt * net, 0.0), ft, ff, a, out))
            has_gas = phases[1][2] > 0.0
            low = has_gas & (m.p0 + q < m.vacuum_floor)
            if not np.any(low):
                break
            q = np.where(low, m.vacuum_floor - m.p0, q)
        ml1, mg1 = phases[0][2], phases[1][2]
        rl, rg = ws.rho_l(q), ws.rho_g(q)
        pabs = np.maximum(m.p0 + q, np.where(has_gas, m.vacuum_floor, -np.inf))
        vl = ml1 / rl
        vg = np.where(has_gas, mg1 / np.where(has_gas, rg, 1.0), 0.0)
        R = vl + vg - V
        C = m.c_l * vl + np.where(has_gas, vg / np.where(has_gas, pabs, 1.0), 0.0)
        # the residual as a pressure error (Pa); a VP at the vacuum floor whose root lies below
        # it counts as converged (eos.py)
        floored = has_gas & (pabs <= m.vacuum_floor * (1.0 + 1e-9)) & (R < 0.0)
        e = np.where(floored, 0.0, np.abs(R) / np.maximum(C, cref))
        return dict(q=q, phases=phases, tl=tl, fl=fl, rl=rl, rg=rg, pabs=pabs, has_gas=has_gas, R=R, C=C, e=e, floored=floored,
                    merit=float(np.sqrt(np.mean(e * e))) if n else 0.0)

    def merit(st, scale):
        """rms residual in Pa with the compressibilities ``scale`` of the line search's base point
        (a fixed scaling: the trial's own C would reward a gas VP for being left at low pressure)."""
        ee = np.where(st["floored"], 0.0, np.abs(st["R"]) / scale)
        return float(np.sqrt(np.mean(ee * ee))) if n else 0.0

    st = residual(q)
    for it in range(max_newton + 1):
        q, R, C, e = st["q"], st["R"], st["C"], st["e"]
        err = float(np.max(e)) if n else 0.0
        tol = newton_tol * (m.p0 + float(np.max(np.abs(q))) if n else m.p0)
        if err <= tol:  # residual below newton_tol x pressure scale
            break
        if accept_pressure_tol is not None:
            # a stalled Newton (update below tol) or the last iteration: accept only a residual below
            # accept_pressure_tol Pa (module doc), else fail (a stall can hide a large residual)
            if last_dq <= tol or it == max_newton:
                if n == 0 or np.all(e <= accept_pressure_tol):
                    break
                raise StepFailed(f"Newton: pressure residual {err:.3g} Pa at VP {int(np.argmax(e))} "
                                 f"after {it} iterations")
        elif last_dq <= tol:
            break
        if it == max_newton and (accept_unconverged or last_dq <= 1e3 * tol):
            break  # slow (limiter / active-set switching) but small, or a fixed number of iterations
        if it == max_newton:
            raise StepFailed(f"Newton: pressure residual {err:.3g} Pa at VP {int(np.argmax(e))} "
                             f"after {max_newton} iterations")
        if upwind == "iterate" and it == UPWIND_ITERS and not fix:
            fix.extend((q[ti] - q[tj] >= 0.0, q[fp] - ws.fq >= 0.0))
            st = residual(q)
        (_, _, _, ftl, ffl, _, _), (_, _, _, ftg, ffg, _, _) = st["phases"]
        # a limited donor gives what it holds whatever its pressure: (almost) no q derivative
        ftl, ffl, ftg, ffg = (np.where(f < 1.0, JAC_EPS * f, f) for f in (ftl, ffl, ftg, ffg))
        rl, rg, pabs, has_gas, tl, fl = st["rl"], st["rg"], st["pabs"], st["has_gas"], st["tl"], st["fl"]
        Wt = dt * (tl[0] * ftl / rl[ti] + tl[3] * ftg / rg[ti])
        Wu = dt * (tl[0] * ftl / rl[tj] + tl[3] * ftg / rg[tj])
        Wf = dt * (fl[0] * ffl / rl[fp] + fl[3] * ffg / rg[fp])
        A.data[:] = np.bincount(ws.pos, weights=np.concatenate([np.maximum(C, 1e-300), Wt, -Wt, Wu, -Wu, Wf]),
                                minlength=A.nnz)
        try:
            dq = splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                      options={"SymmetricMode": True}).solve(R)
        except RuntimeError as exc:  # singular
            raise StepFailed(f"pressure system: {exc}") from None
        if not np.all(np.isfinite(dq)):
            raise StepFailed("non-finite Newton update")
        # chop: a VP holding gas keeps at least a quarter of its absolute pressure per iteration
        dq = np.where(has_gas, np.maximum(dq, np.maximum(-0.75 * pabs, m.vacuum_floor - pabs)), dq)
        dq = np.clip(dq, -dq_max, dq_max)  # no wild overshoot of a stiff liquid VP
        # backtracking on the rms pressure residual (the flux laws are only piecewise smooth)
        lam = 1.0
        scale = np.maximum(C, cref)
        base = merit(st, scale)
        for _ls in range(LINE_SEARCH):
            trial = residual(q + lam * dq)
            if merit(trial, scale) < base or _ls == LINE_SEARCH - 1:
                break
            lam *= 0.5
        last_dq = lam * float(np.max(np.abs(dq)))
        st = trial
    q = st["q"]
    (Mtl, Mfl, _, ftl, ffl, al, ol), (Mtg, Mfg, _, ftg, ffg, ag, og) = st["phases"]
    # 3. conservative mass update from the limited fluxes at q^{n+1} (a donor never goes negative)
    Mtl, Mfl = Mtl / np.where(ftl > 0, ftl, 1.0), Mfl / np.where(ffl > 0, ffl, 1.0)  # raw; alphas re-applied
    Mtg, Mfg = Mtg / np.where(ftg > 0, ftg, 1.0), Mfg / np.where(ffg > 0, ffg, 1.0)
    alphas, outs = [al, ag], [ol, og]
    fl_full = np.zeros(m.n_faces)
    fg_full = np.zeros(m.n_faces)
    fl_full[ws.face_open], fg_full[ws.face_open] = Mfl, Mfg
    wp.launch(zero_rates, n, outputs=[d.rate_liquid, d.rate_gas, d.out_liquid, d.out_gas], device=m.device)
    d.out_liquid.assign(outs[0].astype(dtype))
    d.out_gas.assign(outs[1].astype(dtype))
    d.alpha_liquid.assign(alphas[0].astype(dtype))
    d.alpha_gas.assign(alphas[1].astype(dtype))
    if m.n_throats:
        d.throat_flux_liquid.assign(Mtl.astype(dtype))
        d.throat_flux_gas.assign(Mtg.astype(dtype))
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


class ImplicitRunner:
    """Advance the implicit flow to a target time with dt limited by the saturation change.

    ``advance(t_end)`` returns the number of accepted steps; ``steps`` / ``retries`` count all
    accepted / rejected steps so far; ``dt`` is the next trial step.
    """

    def __init__(self, m, d, dt_max, ds_max=0.05, dt_init=None, dt_min=1e-15, grow=2.0, limiter="inflow",
                 s_dry=0.99, max_newton=8, max_alpha_iter=10, pressure_tol=PRESSURE_TOL):
        if limiter not in ("inflow", "explicit"):
            raise ValueError(f"limiter must be 'inflow' or 'explicit', got {limiter!r}")
        if not 0.0 < s_dry <= m.s_wet:
            raise ValueError(f"s_dry must be in (0, s_wet = {m.s_wet:g}], got {s_dry!r}")
        self.s_dry, self.max_newton, self.max_alpha_iter = float(s_dry), int(max_newton), int(max_alpha_iter)
        self.pressure_tol = None if pressure_tol is None else float(pressure_tol)
        self.m, self.d = m, d
        self.dt_max, self.ds_max, self.dt_min, self.grow = float(dt_max), float(ds_max), float(dt_min), float(grow)
        self.dt = float(dt_init) if dt_init is not None else self.dt_max
        self.limiter = limiter
        self.system = ImplicitSystem(m)
        V = d.vp_volume.numpy().astype(np.float64)
        # ds_max limits the change of liquid volume per step as a fraction of the mean VP volume
        # (|ds_i| V_i / mean V, capped at |ds_i|): a tiny VP may fill in one step
        self.weight = np.minimum(V / V.mean(), 1.0) if len(V) else V
        self.steps = 0
        self.retries = 0
        self.last_failure = ""
        self._rejected = False
        self._last_reject = None
        self.jumps = 0
        self.wet = d.vp_saturation.numpy().astype(np.float64) >= m.s_wet  # hysteresis state (module doc)

    def _save(self):
        d = self.d
        return [(a, a.numpy().copy()) for a in (d.vp_liquid_mass, d.vp_gas_mass, d.vp_pressure, d.vp_saturation,
                                                 d.boundary_mass, d.clipped_mass)], d.step, d.time

    def _restore(self, saved):
        arrays, self.d.step, self.d.time = saved
        for a, v in arrays:
            a.assign(v)

    def step(self, dt):
        """One trial step of dt with the saturation check; returns (accepted, ds)."""
        saved = self._save()
        s0 = saved[0][3][1].astype(np.float64)
        try:
            implicit_step(self.m, self.d, dt, self.system, self.limiter, max_alpha_iter=self.max_alpha_iter,
                          max_newton=self.max_newton, wet=self.wet, accept_pressure_tol=self.pressure_tol)
        except StepFailed as exc:
            self.last_failure = str(exc)
            self._last_reject = None
            return False, float("inf")
        s1 = self.d.vp_saturation.numpy().astype(np.float64)
        ds = float(np.max(np.abs(s1 - s0) * self.weight)) if len(s1) else 0.0
        finite = bool(np.all(np.isfinite(self.d.vp_pressure.numpy())))
        # a jump that does not shrink with dt (a cavitating or filling VP) is a discontinuity of
        # the model, not an error of the step: accept it after one halving shows that
        jump = self._last_reject is not None and ds >= 0.9 * self._last_reject[1] and dt < self._last_reject[0]
        ok = finite and (ds <= self.ds_max or dt <= self.dt_min or jump)
        self._last_reject = None if ok else (dt, ds)
        if ok and jump:
            self.jumps += 1
        if not finite:
            self.last_failure = "non-finite pressure"
        elif not ok:
            self.last_failure = f"saturation change {ds:.3g} > ds_max {self.ds_max:g}"
        if not ok:
            self._restore(saved)
        else:
            self.wet = (s1 >= self.m.s_wet) | (self.wet & (s1 >= self.s_dry))
        return bool(ok), ds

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

    def mass_balance(self):
        return mass_balance(self.m, self.d)
