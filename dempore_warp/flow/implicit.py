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
   point (alpha^0 = 1, alpha^{k+1} from the inflow limited by alpha^k); any round-off negative
   left is clamped and counted in ``clipped_mass`` by ``update_masses``, so the balance stays
   exact.
4. ``ImplicitRunner`` picks dt: a step whose max |s^{n+1} - s^n| exceeds ds_max (or whose
   pressure is non-finite) is undone and retried with dt / 2; after a success dt grows by at
   most ``grow`` towards 0.9 ds_max / ds, capped by dt_max.

Known issue (open, issue 3): on a real network from a mixed wet/dry state, a step can jump by
more than ``ds_max`` at any dt when a channel changes regime within the step: a VP holding a
little gas got a solved pressure below vacuum and the frozen gas flux emptied it. The runner
then shrinks dt to ``dt_min``. Candidate fixes: limit the solved pressure change per step,
re-check the regimes at the new pressure and re-solve (Picard), or clip p_abs > 0 before the
fluxes. The saturated (permeability) and chain cases are unaffected and tested.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import warp as wp
from scipy.sparse.linalg import spsolve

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
        self.pc_coef = m.pc_prefactor * 4.0 * m.sigma * m.cos_theta

    # -- densities (gauge q) --
    def rho_l(self, q):
        return self.m.rho0 * np.exp(self.m.c_l * q)

    def rho_g(self, q):
        return (self.m.p0 + q) / self.m.rt_over_m

    def linearise(self, pa, sa, pb, sb, h, k, outside):
        """Frozen (A_l, c_l, sign_l, A_g, c_g, sign_g): M = A (q_a - q_b + c); sign != 0: the
        flux must satisfy M * sign >= 0 (meniscus), else it is pinned (0). Mirrors channel_rates."""
        m = self.m
        wa, wb = sa >= m.s_wet, sb >= m.s_wet
        both, men, none = wa & wb, wa ^ wb, ~wa & ~wb
        up_a = pa - pb >= 0.0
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


def implicit_step(m, d, dt, system=None, limiter="inflow", max_alpha_iter=50):
    """Advance the flow by one implicit step of dt seconds (host solve; syncs). Returns q^{n+1}
    of the linear solve (gauge, host float64); the state's pressure is the EOS one."""
    ws = system if system is not None else ImplicitSystem(m)
    n, dt = m.n_pores, float(dt)
    dtype = m.precision.np_dtype
    ml = d.vp_liquid_mass.numpy().astype(np.float64)
    mg = d.vp_gas_mass.numpy().astype(np.float64)
    q = d.vp_pressure.numpy().astype(np.float64)
    s = d.vp_saturation.numpy().astype(np.float64)
    rl_i, rg_i = ws.rho_l(q), ws.rho_g(q)
    C = np.maximum(m.c_l * ml / rl_i + mg / rg_i / (m.p0 + q), 1e-300)
    ti, tj, fp = ws.ti, ws.tj, ws.fp
    # 1. frozen channel laws
    tl = ws.linearise(q[ti], s[ti], q[tj], s[tj], ws.th, ws.tk, False)
    fl = ws.linearise(q[fp], s[fp], ws.fq, ws.fs, ws.fh, ws.fk, True)

    def row_weights(lin, i):  # volume-rate conductance and offset seen by VP i
        Al, cl, _, Ag, cg, _ = lin
        return Al / rl_i[i] + Ag / rg_i[i], Al * cl / rl_i[i] + Ag * cg / rg_i[i]

    Wa, Oa = row_weights(tl, ti)
    Wb, Ob = row_weights(tl, tj)
    Wf, Of = row_weights(fl, fp)
    # 2. assemble and solve
    vals = np.concatenate([C / dt, Wa, -Wa, Wb, -Wb, Wf])
    A = ws.A
    A.data[:] = np.bincount(ws.pos, weights=vals, minlength=A.nnz)
    rhs = C / dt * q
    np.add.at(rhs, ti, -Oa)
    np.add.at(rhs, tj, Ob)
    np.add.at(rhs, fp, Wf * ws.fq - Of)
    q1 = spsolve(A, rhs) if n else np.zeros(0)
    # 3. frozen fluxes at q^{n+1}
    Al, cl, sl, Ag, cg, sg = tl
    Mtl = _constrain(Al * (q1[ti] - q1[tj] + cl), sl)
    Mtg = _constrain(Ag * (q1[ti] - q1[tj] + cg), sg)
    Al, cl, sl, Ag, cg, sg = fl
    Mfl = _constrain(Al * (q1[fp] - ws.fq + cl), sl)
    Mfg = _constrain(Ag * (q1[fp] - ws.fq + cg), sg)
    alphas, outs = [], []
    for mass, Mt, Mf in ((ml, Mtl, Mfl), (mg, Mtg, Mfg)):
        out = np.zeros(n)
        np.add.at(out, ti, np.maximum(Mt, 0.0))
        np.add.at(out, tj, np.maximum(-Mt, 0.0))
        np.add.at(out, fp, np.maximum(Mf, 0.0))
        res_in = np.zeros(n)
        np.add.at(res_in, fp, np.maximum(-Mf, 0.0))
        a = _alpha(mass, out, np.zeros(n), dt) if limiter == "explicit" else np.ones(n)
        if limiter != "explicit":
            for _ in range(max_alpha_iter):
                inflow = res_in.copy()
                np.add.at(inflow, tj, np.maximum(Mt, 0.0) * a[ti])
                np.add.at(inflow, ti, np.maximum(-Mt, 0.0) * a[tj])
                a_new = _alpha(mass, out, inflow, dt)
                if np.array_equal(a_new, a):
                    break
                a = a_new
        alphas.append(a)
        outs.append(out)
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
    d.vp_pressure.assign(q1.astype(dtype))  # Newton guess for the EOS
    update_pressure(m, d)
    d.step += 1
    d.time += dt
    return q1


class ImplicitRunner:
    """Advance the implicit flow to a target time with dt limited by the saturation change.

    ``advance(t_end)`` returns the number of accepted steps; ``steps`` / ``retries`` count all
    accepted / rejected steps so far; ``dt`` is the next trial step.
    """

    def __init__(self, m, d, dt_max, ds_max=0.05, dt_init=None, dt_min=1e-15, grow=2.0, limiter="inflow"):
        if limiter not in ("inflow", "explicit"):
            raise ValueError(f"limiter must be 'inflow' or 'explicit', got {limiter!r}")
        self.m, self.d = m, d
        self.dt_max, self.ds_max, self.dt_min, self.grow = float(dt_max), float(ds_max), float(dt_min), float(grow)
        self.dt = float(dt_init) if dt_init is not None else self.dt_max
        self.limiter = limiter
        self.system = ImplicitSystem(m)
        self.steps = 0
        self.retries = 0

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
        implicit_step(self.m, self.d, dt, self.system, self.limiter)
        s1 = self.d.vp_saturation.numpy().astype(np.float64)
        ds = float(np.max(np.abs(s1 - s0))) if len(s1) else 0.0
        ok = np.all(np.isfinite(self.d.vp_pressure.numpy())) and (ds <= self.ds_max or dt <= self.dt_min)
        if not ok:
            self._restore(saved)
        return bool(ok), ds

    def advance(self, t_end):
        d, taken = self.d, 0
        t_end = float(t_end)
        while t_end - d.time > 1e-12 * max(abs(t_end), 1e-300):
            dt = min(self.dt, self.dt_max, t_end - d.time)
            ok, ds = self.step(dt)
            if not ok:
                self.retries += 1
                self.dt = max(0.5 * dt, self.dt_min)
                continue
            taken += 1
            self.steps += 1
            fac = self.grow if ds <= 0.0 else float(np.clip(0.9 * self.ds_max / ds, 0.5, self.grow))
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
