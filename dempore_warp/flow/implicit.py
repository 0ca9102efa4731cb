"""Implicit flow step (docs/model.md §6, docs/numerics.md §2-3): fully implicit backward Euler,
Newton on (pressure, saturation) per VP, then a conservative mass update.

Unknowns per VP: gauge pressure q and liquid volume fraction s (in [0, 1]). The EOS holds by
construction, m_l = rho_l(q) s V, m_g = rho_g(max(q, q_floor)) (1 - s) V (laws.py), and the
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
Newton: the Jacobian is analytic (host, float64, scipy.sparse; the laws and their partials are
laws.py's, evaluated by CPU kernels: ``ImplicitSystem.laws``), rows scaled by rho V,
solved by the block LU of its pattern (block_lu.py), SuperLU where that refuses (``lu_solve``); an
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
The loop and the mass update are newton_common's (``newton_solve``, ``conservative_update``), shared
with the device Newton; this module's ``HostNewton`` is their host backend.
Mass update: the fluxes at the converged state, scattered pairwise (``scatter_fluxes``: what
leaves one VP enters the other, boundary masses counted), then the EOS (``update_pressure``);
mass is conserved to round-off whatever the Newton tolerance.
``ImplicitRunner`` picks dt: a step whose largest saturation change (weighted by V_i / mean V,
capped at 1: a tiny VP may fill in one step) exceeds ds_max, or whose Newton fails, is undone and
retried at dt / 2; after a success dt grows by at most ``grow`` towards 0.9 ds_max / ds. What it
does around a step (undo, saturation change, wet flags, warm-start history) is ``HostSteps``'
or newton_device.DeviceSteps'.
The alternatives measured against these choices are in docs/numerics.md §7.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import warp as wp
from scipy.sparse.linalg import splu

from .block_lu import BlockLU, ScheduleTooLarge
from .explicit import FlowDiverged, mass_balance
from .fluxes import host_conductances, raw_fluxes
from .launches import Launches
from .laws import make_flow_laws
from .newton_common import (
    DS_CHOP,
    MAX_NEWTON,
    PREDICTORS,
    ROUNDOFF,
    STALL_TOL,  # noqa: F401
    Norms,
    StepFailed,
    conservative_update,
    newton_solve,
)
from .newton_device import DeviceSteps
from .newton_kernels import VP_C, VP_DRHO_G, VP_DRHO_L, VP_LAWS, VP_RHO_G, VP_RHO_L, channel_laws, vp_laws

PREDICT_MAX = 4.0  # largest dt / dt_last of the linear predictor (a step after one cut short by an output time)


@dataclass
class PhaseRates:
    """One phase's mass rates a -> b of a set of channels (kg/s; a throat's i -> j, a face's VP ->
    reservoir) and their partials in the pressures (kg/s/Pa, gauge) and liquid fractions (kg/s)
    of sides a and b: laws.channel_rates."""

    rate: np.ndarray
    d_qa: np.ndarray
    d_qb: np.ndarray
    d_sa: np.ndarray
    d_sb: np.ndarray


@dataclass
class ChannelRates:
    """Both phases' PhaseRates of a set of channels (the throats, or the open faces)."""

    liquid: PhaseRates
    gas: PhaseRates

    @classmethod
    def from_rows(cls, rows):
        """From newton_kernels.channel_laws' (10, nc) output: the liquid's 5 rows, then the gas's."""
        rows = rows.copy()
        return cls(PhaseRates(*rows[:5]), PhaseRates(*rows[5:]))


@dataclass
class VPLaws:
    """The VP laws at an iterate (host float64, per VP; laws.py): densities (kg/m^3), their
    partials in q (kg/m^3/Pa) and the compressibility C (1/Pa)."""

    rho_l: np.ndarray
    drho_l: np.ndarray
    rho_g: np.ndarray
    drho_g: np.ndarray
    compressibility: np.ndarray


@dataclass
class ColumnOrder:
    """lu_solve's column order for one matrix size, with the gather that applies it to that
    structure: ``A[:, order]`` of a matrix of structure (``indptr``, ``indices``) has the data
    ``A.data[gather]`` in the structure of ``permuted`` (A[:, order] keeps each column's rows in
    order, so the two are the same matrix to the bit)."""

    order: np.ndarray
    indptr: np.ndarray | None = None
    indices: np.ndarray | None = None
    gather: np.ndarray | None = None
    permuted: sp.csc_matrix | None = None

    def apply(self, A):
        """A[:, order], from the gather where A has the structure it was built for."""
        if self.indptr is None or not (
            np.array_equal(A.indptr, self.indptr) and np.array_equal(A.indices, self.indices)
        ):
            lengths = np.diff(A.indptr)[self.order]
            indptr = np.concatenate([[0], np.cumsum(lengths)]).astype(A.indptr.dtype)
            self.gather = np.arange(indptr[-1]) + np.repeat(A.indptr[self.order] - indptr[:-1], lengths)
            self.indptr, self.indices = A.indptr.copy(), A.indices.copy()
            self.permuted = sp.csc_matrix((A.data[self.gather], A.indices[self.gather], indptr), shape=A.shape)
        else:
            self.permuted.data = A.data[self.gather]
        return self.permuted


@dataclass
class JacobianPattern:
    """J's CSC structure (ImplicitSystem.jacobian): ``slot`` maps each entry of
    jacobian_pattern into ``indices`` (row of each stored value; ``indptr`` the column starts)."""

    slot: np.ndarray
    indices: np.ndarray
    indptr: np.ndarray
    nnz: int


class HostLaws:
    """The host Newton's laws on the CPU device: newton_kernels.channel_laws over the throats and
    over the open faces, newton_kernels.vp_laws over the VPs, each launch recorded once on arrays
    whose numpy views take the iterate in and the laws out."""

    def __init__(self, ws):
        m, cpu, f64, i32 = ws.m, "cpu", wp.float64, wp.int32

        def a(x, dtype=f64):
            return wp.array(np.ascontiguousarray(x), dtype=dtype, device=cpu)

        n, nt, nf = m.n_pores, len(ws.throat_i), len(ws.face_pore)
        q, s, wet = (
            wp.zeros(n, dtype=f64, device=cpu),
            wp.zeros(n, dtype=f64, device=cpu),
            wp.zeros(n, dtype=i32, device=cpu),
        )
        c = make_flow_laws(m)
        throats = (
            a(ws.throat_i, i32),
            a(ws.throat_j, i32),
            a(ws.throat_aperture),
            a(ws.throat_conductance),
            a(np.zeros(nt)),
            a(np.zeros(nt)),
            a(np.zeros(nt, np.int32), i32),
            0,
        )
        faces = (
            a(ws.face_pore, i32),
            a(ws.face_pore, i32),
            a(ws.face_aperture),
            a(ws.face_conductance),
            a(ws.face_pressure),
            a(ws.face_fraction),
            a(ws.face_wet.astype(np.int32), i32),
            1,
        )
        outs = [
            wp.zeros((10, nt), dtype=f64, device=cpu),
            wp.zeros((10, nf), dtype=f64, device=cpu),
            wp.zeros((VP_LAWS, n), dtype=f64, device=cpu),
        ]
        self.cmds = [
            wp.launch(channel_laws, len(g[0]), inputs=[*g, c, q, s, wet], outputs=[o], device=cpu, record_cmd=True)
            for g, o in zip((throats, faces), outs[:2])
            if len(g[0])
        ]
        if n:
            self.cmds.append(wp.launch(vp_laws, n, inputs=[c, q, s], outputs=[outs[2]], device=cpu, record_cmd=True))
        self.q, self.s, self.wet = q.numpy(), s.numpy(), wet.numpy()
        self.throat_rows, self.face_rows, self.vp_rows = (o.numpy() for o in outs)
        self._keep = (throats, faces, outs, q, s, wet)  # the recorded launches' arrays

    def __call__(self, q, s, wet):
        """(throats' ChannelRates, open faces' ChannelRates, VPLaws) at the iterate (q, s) with
        the wet flags ``wet``."""
        self.q[:], self.s[:], self.wet[:] = q, s, wet
        for cmd in self.cmds:
            cmd.launch()
        v = self.vp_rows.copy()
        return (
            ChannelRates.from_rows(self.throat_rows),
            ChannelRates.from_rows(self.face_rows),
            VPLaws(v[VP_RHO_L], v[VP_DRHO_L], v[VP_RHO_G], v[VP_DRHO_G], v[VP_C]),
        )


class ImplicitSystem:
    """Host copies of the network geometry (float64; the faces' arrays are of the open faces
    alone) and the host Newton's laws."""

    def __init__(self, m, pattern=None, orders=None):
        self.m = m
        self.throat_i = m.throat_i.numpy().astype(np.int64)
        self.throat_j = m.throat_j.numpy().astype(np.int64)
        self.throat_aperture = m.throat_aperture.numpy().astype(np.float64)
        is_open = m.face_open.numpy() != 0
        self.face_open = is_open  # over all faces
        self.face_pore = m.face_pore.numpy().astype(np.int64)[is_open]
        self.face_aperture = m.face_aperture.numpy().astype(np.float64)[is_open]
        self.throat_conductance, face_conductance = host_conductances(m)  # k = h^3 t_z / (12 L), m^3
        self.face_conductance = face_conductance[is_open]
        self.face_pressure = m.face_pressure.numpy().astype(np.float64)[is_open]  # reservoir, gauge Pa
        self.face_fraction = m.face_liquid_fraction.numpy().astype(np.float64)[is_open]  # reservoir's liquid
        self.face_wet = self.face_fraction >= m.s_wet
        self.pattern = pattern  # JacobianPattern (jacobian): the topology's, kept across geometry changes
        # lu_solve's factorizations of the same network: ColumnOrder by matrix size, the BlockLU at "block"
        self.orders = {} if orders is None else orders
        self.general_solves = 0  # J solved by SuperLU where the block LU refused it
        self._laws = None  # HostLaws, built at the first evaluation
        self.launches = Launches(m.device)  # the mass update's launches on the state's device
        self.linear_iterations = 0  # (no iterative linear solver)
        self.newton_iterations = 0  # of the last implicit_step (the iterations it did, failed or not)
        self.predicted_starts = 0  # implicit_steps that started from the predicted iterate
        self.liquid_solves = 0  # Newton iterations solved on the liquid rows alone (no gas: implicit_step)

    def jacobian_pattern(self):
        """(rows, cols) of J's entries in the order implicit_step lists their values: the VP
        accumulation terms, each phase's throat terms (q then s columns), the face terms."""
        n, ti, tj, fp = self.m.n_pores, self.throat_i, self.throat_j, self.face_pore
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
            self.pattern = JacobianPattern(slot, (keys % n2).astype(np.int32), indptr, len(keys))
        pt = self.pattern
        return sp.csc_matrix(
            (np.bincount(pt.slot, weights=vals, minlength=pt.nnz), pt.indices, pt.indptr), shape=(n2, n2)
        )

    def lu_solve(self, A, rhs):
        """A x = rhs. J (2n x 2n) by the block LU of its pattern (block_lu.py), built at the
        first call and kept; where that refuses (a tiny pivot, a residual it cannot refine), for a
        network whose fill exceeds its update list's limit, and for other sizes (the liquid rows
        alone), by ``superlu_solve``. RuntimeError where A is singular."""
        n2 = 2 * self.m.n_pores
        blu = self.orders.get("block")
        if A.shape[0] == n2 and n2 and blu is not False:
            if blu is None or not blu.matches(A):
                try:
                    blu = BlockLU(self.m.n_pores, self.throat_i, self.throat_j, A.indptr, A.indices)
                except ScheduleTooLarge:
                    blu = False  # this network's fill is too large for the list: SuperLU from now on
                self.orders["block"] = blu
            if blu and blu.factor(A):
                x = blu.solve(rhs)
                if x is not None:
                    return x
            self.general_solves += 1
        return self.superlu_solve(A, rhs)

    def superlu_solve(self, A, rhs):
        """A x = rhs by SuperLU with COLAMD's column order, computed at the first call for A's
        size and kept: A's structure is the network's (jacobian keeps explicit zeros) and COLAMD
        reads the structure alone, so A[:, order] in its natural order is factorized as
        ``splu(A, permc_spec="COLAMD")`` would (the same fill to a few entries; x the same or at
        round-off) without ordering it again (studies/lu_order); the permuted structure is built
        once too (ColumnOrder). RuntimeError where A is singular."""
        co = self.orders.get(A.shape[0])
        if co is None:
            lu = splu(A, permc_spec="COLAMD")
            self.orders[A.shape[0]] = ColumnOrder(np.argsort(lu.perm_c))
            return lu.solve(rhs)
        y = splu(co.apply(A), permc_spec="NATURAL").solve(rhs)
        x = np.empty_like(y)
        x[co.order] = y
        return x

    def laws(self, q, s, wet):
        """(throats' ChannelRates, open faces' ChannelRates, VPLaws) at the iterate (q, s) (gauge
        Pa, liquid fractions) with the frozen wet flags ``wet``: laws.py's functions, the device
        Newton's own, through newton_kernels.channel_laws and vp_laws on the CPU device
        (tests/flow/test_flow_host_laws.py checks them against numpy on every branch)."""
        if self._laws is None:
            self._laws = HostLaws(self)
        return self._laws(q, s, wet)


def _net_out(ws, Ft, Ff, n):
    """Net mass rate out of each VP: throat fluxes Ft (i -> j), face fluxes Ff (out of the VP)."""
    return (
        np.bincount(ws.throat_i, weights=Ft, minlength=n)
        - np.bincount(ws.throat_j, weights=Ft, minlength=n)
        + np.bincount(ws.face_pore, weights=Ff, minlength=n)
    )


def _net_abs(ws, Ft, Ff, n):
    """Sum of the magnitudes of each VP's throat and face fluxes (the scale of its round-off)."""
    a, b = np.abs(Ft), np.abs(Ff)
    return (
        np.bincount(ws.throat_i, weights=a, minlength=n)
        + np.bincount(ws.throat_j, weights=a, minlength=n)
        + np.bincount(ws.face_pore, weights=b, minlength=n)
    )


@dataclass
class Evaluation:
    """The laws and residuals of the host Newton at one iterate: the channels' rates, the VP laws,
    the phase residuals R_l, R_g (mass balances over rho V: volume fractions) and their round-off
    floor ``noise``."""

    throats: ChannelRates
    faces: ChannelRates
    vp: VPLaws
    R_l: np.ndarray
    R_g: np.ndarray
    noise: np.ndarray


class HostNewton:
    """The host backend of newton_common.newton_solve for one step of dt (implicit_step's
    arguments): the iterate (q, s) and its Evaluation as numpy arrays, J assembled from the
    laws' partials (rows scaled by rho V), solved by ``ImplicitSystem.lu_solve``."""

    def __init__(self, m, d, dt, ws, wet=None, guess=None, predicted=None, liquid_solve=True):
        self.m, self.system, self.dt, self.n = m, ws, dt, m.n_pores
        self.ml0 = d.vp_liquid_mass.numpy().astype(np.float64)
        self.mg0 = d.vp_gas_mass.numpy().astype(np.float64)
        q = d.vp_pressure.numpy().astype(np.float64)
        s = d.vp_saturation.numpy().astype(np.float64)
        self.V = V = d.vp_volume.numpy().astype(np.float64)
        self.wet = s >= m.s_wet if wet is None else np.asarray(wet, dtype=bool)
        if guess is not None:
            q, s = np.asarray(guess[0], dtype=np.float64), np.asarray(guess[1], dtype=np.float64)
        self.q, self.s, self.predicted = q, s, predicted
        self.no_gas_in = bool(liquid_solve) and bool(np.all(ws.face_wet)) and bool(np.all(self.mg0 == 0.0))
        self.scale_l = 1.0 / (m.rho0 * V)
        self.scale_g = 1.0 / (((m.p0 + 0.0) / m.rt_over_m) * V)
        fq_max = float(np.max(np.abs(ws.face_pressure))) if len(ws.face_pressure) else 0.0
        self.dq_max = 0.5 * (m.p0 + float(np.max(np.abs(q))) + fq_max)

    def evaluate(self, q, s):
        """The Evaluation (laws, residuals, their round-off floor) at the iterate (q, s)."""
        ws, n, dt, V = self.system, self.n, self.dt, self.V
        throats, faces, vp = ws.laws(q, s, self.wet)
        Fl_t, Fl_f, Fg_t, Fg_f = throats.liquid.rate, faces.liquid.rate, throats.gas.rate, faces.gas.rate
        ml, mg = vp.rho_l * s * V, vp.rho_g * (1.0 - s) * V
        Rl = (ml - self.ml0 + dt * _net_out(ws, Fl_t, Fl_f, n)) * self.scale_l
        Rg = (mg - self.mg0 + dt * _net_out(ws, Fg_t, Fg_f, n)) * self.scale_g
        # the round-off floor of each residual: its masses and its channel fluxes carry ~eps relative
        # error, which a VP of tiny V (the volume floor) turns into a large pressure error
        Nl = ROUNDOFF * (ml + self.ml0 + dt * _net_abs(ws, Fl_t, Fl_f, n)) * self.scale_l
        Ng = ROUNDOFF * (mg + self.mg0 + dt * _net_abs(ws, Fg_t, Fg_f, n)) * self.scale_g
        return Evaluation(throats, faces, vp, Rl, Rg, np.maximum(Nl, Ng))

    def norms(self, ev, q, base=None):
        """Norms of ``ev`` at the iterate with pressure q: the residual as a pressure error (Pa),
        volume fraction / compressibility; the largest of what exceeds the round-off floor;
        ``rms_at_base`` at the compressibilities ``base`` (default ev's own)."""
        if self.n == 0:
            return Norms(0.0, 0.0, 0.0, 0.0)
        C = ev.vp.compressibility
        e = np.maximum(np.abs(ev.R_l), np.abs(ev.R_g))
        ec = e / C
        rms = float(np.sqrt(np.mean(ec * ec)))
        if base is not None:
            eb = e / base
            rms_at_base = float(np.sqrt(np.mean(eb * eb)))
        else:
            rms_at_base = rms
        return Norms(float(np.max(np.maximum(ec - ev.noise / C, 0.0))), rms, rms_at_base, float(np.max(np.abs(q))))

    def start(self):
        self.ev = self.evaluate(self.q, self.s)
        got = self.norms(self.ev, self.q)
        if self.predicted is not None:
            qp, sp_ = (np.asarray(a, dtype=np.float64) for a in self.predicted)
            cand = self.evaluate(qp, sp_)
            got_p = self.norms(cand, qp)
            if got_p.largest < got.largest:
                self.q, self.s, self.ev, got = qp, sp_, cand, got_p
                self.system.predicted_starts += 1
        return got

    def worst_vp(self):
        return int(np.argmax(np.maximum(np.abs(self.ev.R_l), np.abs(self.ev.R_g))))

    def jacobian(self):
        """J at the iterate (CSC), its entries in ImplicitSystem.jacobian_pattern's order: unknowns
        q (0..n-1), s (n..2n-1); rows liquid (0..n-1), gas (n..2n-1)."""
        ws, dt, ev, s, V = self.system, self.dt, self.ev, self.s, self.V
        ti, tj, fp, scale_l, scale_g = ws.throat_i, ws.throat_j, ws.face_pore, self.scale_l, self.scale_g
        vp = ev.vp
        vals = [
            vp.drho_l * s * V * scale_l,
            vp.rho_l * V * scale_l,
            vp.drho_g * (1.0 - s) * V * scale_g,
            -vp.rho_g * V * scale_g,
        ]
        for ph, sc in ((ev.throats.liquid, scale_l), (ev.throats.gas, scale_g)):
            for a, b in ((ph.d_qa, ph.d_qb), (ph.d_sa, ph.d_sb)):
                # row i: +dt dF; row j: -dt dF; columns i (side a), j (side b)
                vals += [dt * a * sc[ti], dt * b * sc[ti], -dt * a * sc[tj], -dt * b * sc[tj]]
        for ph, sc in ((ev.faces.liquid, scale_l), (ev.faces.gas, scale_g)):
            vals += [dt * ph.d_qa * sc[fp], dt * ph.d_sa * sc[fp]]
        return ws.jacobian(np.concatenate(vals))

    def solve(self, tol):
        ws, n, ev = self.system, self.n, self.ev
        J = self.jacobian()
        liquid = self.no_gas_in and bool(np.all(self.wet)) and bool(np.all(self.s == 1.0))
        try:
            if liquid:
                dx = np.concatenate([ws.lu_solve(J[:n, :n].tocsc(), -ev.R_l), np.zeros(n)])
                ws.liquid_solves += 1
            else:
                dx = ws.lu_solve(J, -np.concatenate([ev.R_l, ev.R_g]))
        except RuntimeError as exc:  # singular
            raise StepFailed(f"Newton: singular Jacobian ({exc})") from None
        if not np.all(np.isfinite(dx)):
            raise StepFailed("Newton: non-finite update")
        self.dq = np.clip(dx[:n], -self.dq_max, self.dq_max)
        self.ds = np.clip(dx[n:], -DS_CHOP, DS_CHOP)

    def trial(self, lam):
        self.qt, self.st = self.q + lam * self.dq, np.clip(self.s + lam * self.ds, 0.0, 1.0)
        self.ev_t = self.evaluate(self.qt, self.st)
        # the line search's merit keeps the scaling of its base point
        return self.norms(self.ev_t, self.qt, base=self.ev.vp.compressibility)

    def accept(self):
        self.q, self.s, self.ev = self.qt, self.st, self.ev_t

    def write_state(self, d):
        m, ws, ev = self.m, self.system, self.ev
        dtype = m.precision.np_dtype
        if m.n_throats:
            d.throat_flux_liquid.assign(ev.throats.liquid.rate.astype(dtype))
            d.throat_flux_gas.assign(ev.throats.gas.rate.astype(dtype))
        if m.n_faces:
            fl_full, fg_full = np.zeros(m.n_faces), np.zeros(m.n_faces)
            fl_full[ws.face_open], fg_full[ws.face_open] = ev.faces.liquid.rate, ev.faces.gas.rate
            d.face_flux_liquid.assign(fl_full.astype(dtype))
            d.face_flux_gas.assign(fg_full.astype(dtype))
        d.vp_pressure.assign(self.q.astype(dtype))  # Newton guess for the EOS


def implicit_step(
    m,
    d,
    dt,
    system=None,
    wet=None,
    newton_tol=1e-7,
    max_newton=MAX_NEWTON,
    accept_tol=0.0,
    guess=None,
    predicted=None,
    liquid_solve=True,
):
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
    dt = float(dt)
    newton = HostNewton(m, d, dt, ws, wet=wet, guess=guess, predicted=predicted, liquid_solve=liquid_solve)
    newton_solve(newton, m.p0, m.n_pores, newton_tol=newton_tol, max_newton=max_newton, accept_tol=accept_tol)
    conservative_update(m, d, dt, ws.launches, newton)
    return newton.q


LINEAR_SOLVERS = ("direct", "iterative")
AUTO_ITERATIVE_MIN_VPS = 20_000  # linear_solver auto: iterative from this many VPs


def pick_linear_solver(choice, m):
    """``auto``: the device Newton (BiCGSTAB + the flow's preconditioner) for networks of
    AUTO_ITERATIVE_MIN_VPS VPs or more, on cuda and on the CPU, else the host LU (below that
    size the LU is a few ms, and BiCGSTAB with block Jacobi can stall on the contrast of a
    steady saturated network, costing a host fallback anyway; docs/numerics.md §4). The host
    Newton evaluates its laws with Warp's CPU kernels: where this Warp build has no CPU device
    (no LLVM JIT), ``auto`` takes the device Newton and ``direct`` is refused."""
    host = wp.is_cpu_available()
    if choice == "direct" and not host:
        raise RuntimeError(
            "config key 'flow.linear_solver': direct needs Warp's CPU device for the host Newton's laws, "
            "which this Warp build lacks; use --set flow.linear_solver=iterative (or auto)"
        )
    if choice != "auto":
        return choice
    return "iterative" if m.n_pores >= AUTO_ITERATIVE_MIN_VPS or not host else "direct"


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


@dataclass
class StepStart:
    """Host copies of the state's masses, pressure, saturation and boundary counters at a step's
    start, with its clock: what undoes a rejected host step."""

    FIELDS = ("vp_liquid_mass", "vp_gas_mass", "vp_pressure", "vp_saturation", "boundary_mass", "clipped_mass")
    copies: dict  # FlowState field name -> host copy
    step: int
    time: float

    @classmethod
    def of(cls, d):
        return cls({f: getattr(d, f).numpy().copy() for f in cls.FIELDS}, d.step, d.time)

    def restore(self, d):
        for f, v in self.copies.items():
            getattr(d, f).assign(v)
        d.step, d.time = self.step, self.time


@dataclass
class WarmHistory:
    """What the host runner's warm start and predictor remember of the last accepted step k:
    the wet flags of step k-1 (None before a second step) and of step k, q and s at its start."""

    wet_before: np.ndarray | None
    wet_last: np.ndarray
    q_last: np.ndarray
    s_last: np.ndarray


class HostSteps:
    """What ImplicitRunner needs around a host Newton step (newton_device.DeviceSteps' interface,
    on host arrays): the step's system, a host copy of the state to undo a rejected step, the
    weighted saturation change, the wet flags and the warm start's and predictor's history."""

    def __init__(self, m, d, weight, wet, liquid_solve=True):
        self.m, self.d, self.weight, self.liquid_solve = m, d, weight, bool(liquid_solve)
        self.flags = wet
        self._history = None  # WarmHistory of the last accepted step
        self._start = None  # StepStart of the step under way

    @property
    def flags(self):
        """Wet flags (host bool)."""
        return self._wet

    @flags.setter
    def flags(self, wet):
        self._wet = np.asarray(wet, dtype=bool)

    def system(self, old):
        """The Newton's ImplicitSystem for the model's geometry (J's pattern and the LU's column
        orders kept from ``old``: the same network)."""
        return ImplicitSystem(
            self.m, pattern=old.pattern if old is not None else None, orders=old.orders if old is not None else None
        )

    def save(self):
        self._start = StepStart.of(self.d)
        return self._start

    def restore(self, saved):
        saved.restore(self.d)

    def take(self, dt, system, ratio, warm_start, **opts):
        """implicit_step from the warm start's and the predictor's iterates (``ratio``: the
        predictor's dt / dt_last, or None)."""
        guess, predicted = self._guess(ratio, warm_start)
        implicit_step(
            self.m,
            self.d,
            dt,
            system,
            wet=self._wet,
            guess=guess,
            predicted=predicted,
            liquid_solve=self.liquid_solve,
            **opts,
        )

    def _guess(self, ratio, warm_start):
        """Newton's first iterates: (the state with the warm start, or None: the state; the
        predictor's, or None)."""
        h = self._history
        if h is None:
            return None, None
        back = (
            (h.wet_before == self._wet) & (h.wet_last != self._wet) if warm_start and h.wet_before is not None else None
        )
        q = self._start.copies["vp_pressure"].astype(np.float64)
        s = self._start.copies["vp_saturation"].astype(np.float64)
        guess = None
        if back is not None and back.any():
            q[back], s[back] = h.q_last[back], h.s_last[back]
            guess = q, s
        if ratio is None:
            return guess, None
        held = h.wet_last == self._wet
        qp = q.copy()
        qp[held] += ratio * (q[held] - h.q_last[held])
        return guess, (qp, s)

    def change(self):
        """(largest weighted saturation change since save(), all pressures finite)."""
        s0 = self._start.copies["vp_saturation"].astype(np.float64)
        s1 = self.d.vp_saturation.numpy().astype(np.float64)
        ds = float(np.max(np.abs(s1 - s0) * self.weight)) if len(s1) else 0.0
        return ds, bool(np.all(np.isfinite(self.d.vp_pressure.numpy())))

    def remember(self):
        """After an accepted step (before its flags are updated): keep its flags and start."""
        start = self._start.copies
        self._history = WarmHistory(
            None if self._history is None else self._history.wet_last,
            self._wet.copy(),
            start["vp_pressure"].astype(np.float64),
            start["vp_saturation"].astype(np.float64),
        )

    def update_wet(self, s_dry):
        s1 = self.d.vp_saturation.numpy().astype(np.float64)
        self._wet = (s1 >= self.m.s_wet) | (self._wet & (s1 >= s_dry))

    def history(self):
        """As ImplicitRunner.warm_history: (flags k-1 or None, flags k, q, s) or None."""
        h = self._history
        return None if h is None else (h.wet_before, h.wet_last, h.q_last, h.s_last)

    def set_history(self, h):
        self._history = None if h is None else WarmHistory(*(None if a is None else np.asarray(a) for a in h))


class ImplicitRunner:
    """Advance the implicit flow to a target time with dt limited by the saturation change.

    ``advance(t_end)`` returns the number of accepted steps; ``steps`` / ``retries`` count all
    accepted / rejected steps so far; ``dt`` is the next trial step. Wet flags with hysteresis
    (module doc): a VP becomes wet at s >= s_wet and stays wet until s < s_dry.
    ``linear_solver``: "direct" (Newton on the host, sparse LU, this module), "iterative"
    (Newton on the flow's device, BiCGSTAB with ``preconditioner`` amg, cpr or jacobi:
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

    def __init__(
        self,
        m,
        d,
        dt_max,
        ds_max=0.05,
        dt_init=None,
        dt_min=1e-15,
        grow=2.0,
        s_dry=0.99,
        max_newton=MAX_NEWTON,
        newton_tol=1e-7,
        accept_tol=1e3,
        linear_solver="direct",
        linear_tol=1e-6,
        linear_maxiter=500,
        preconditioner="amg",
        warm_start=True,
        amg_precision="float32",
        predictor="auto",
        liquid_solve=True,
    ):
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
        self.last_failure = ""
        self._rejected = False
        wet = d.vp_saturation.numpy().astype(np.float64) >= m.s_wet
        # the backend: the step, its undo, saturation change, wet flags and warm-start history
        if self.iterative:
            self._steps = DeviceSteps(
                m,
                d,
                self.weight,
                wet,
                system_options=dict(
                    newton_tol=self.newton_tol,
                    linear_tol=self.linear_tol,
                    linear_maxiter=self.linear_maxiter,
                    preconditioner=preconditioner,
                    amg_precision=amg_precision,
                    liquid_solve=self.liquid_solve,
                ),
            )
        else:
            self._steps = HostSteps(m, d, self.weight, wet, liquid_solve=self.liquid_solve)
        self.system = None
        self.refresh_geometry()

    def refresh_geometry(self):
        """The model's V, h, L changed in place (coupling): rebuild (or refresh) the Newton's system."""
        self.system = self._steps.system(self.system)

    @property
    def wet(self):
        """Wet flags (host bool copy; checkpoints save and restore them)."""
        return self._steps.flags

    @wet.setter
    def wet(self, flags):
        self._steps.flags = flags

    @property
    def linear_iterations(self):
        """Iterations of the iterative linear solver so far (0 with the direct one)."""
        return self.system.linear_iterations

    def step(self, dt):
        """One trial step of dt with the saturation check; returns (accepted, ds)."""
        steps = self._steps
        start = steps.save()
        opts = dict(newton_tol=self.newton_tol, max_newton=self.max_newton, accept_tol=self.accept_tol)
        try:
            steps.take(dt, self.system, self._predict_ratio(dt), self.warm_start, **opts)
        except StepFailed as exc:
            self.last_failure = str(exc)
            return False, float("inf")
        finally:
            self.newton_iterations += self.system.newton_iterations
        ds, finite = steps.change()
        ok = finite and (ds <= self.ds_max or dt <= self.dt_min)
        if not finite:
            self.last_failure = "non-finite pressure"
        elif not ok:
            self.last_failure = f"saturation change {ds:.3g} > ds_max {self.ds_max:g}"
        if not ok:
            steps.restore(start)
            return False, ds
        steps.remember()
        steps.update_wet(self.s_dry)
        self.last_dt = float(dt)
        return True, ds

    def _predict_ratio(self, dt):
        """dt / dt_last of the linear predictor (capped), or None (no predictor, or no step yet)."""
        if self.predictor != "linear" or not self.last_dt:
            return None
        return min(float(dt) / self.last_dt, PREDICT_MAX)

    @property
    def warm_history(self):
        """What the warm start remembers, as host arrays (flags of step k-1 or None, flags of
        step k, q and s at step k's start) or None; checkpoints save and restore it."""
        return self._steps.history()

    @warm_history.setter
    def warm_history(self, h):
        self._steps.set_history(h)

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
                    raise FlowDiverged(
                        f"implicit flow: step {d.step} at t = {d.time:.6g} s fails even at "
                        f"dt_min = {self.dt_min:g} s ({self.last_failure})"
                    )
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
