"""Implicit flow step on the flow's device (docs/numerics.md §4): the Newton of implicit.py, with every
array on the device and an iterative linear solve (``flow.linear_solver: iterative``).

Same unknowns, residuals, laws, scaling, update limits, line search and convergence tests as
implicit.py (its module doc), and the same loop and mass update (newton_common's ``newton_solve``
and ``conservative_update``, with ``DeviceNewton`` their backend); what differs is where they
run and how J dx = -R is solved:
- the laws and their analytic partials are laws.py's Warp functions (the host Newton's too:
  ``ImplicitSystem.laws``), evaluated per throat and per boundary face (newton_kernels.py);
- J is a block-sparse matrix of 2 x 2 blocks (rows: liquid, gas mass balance; columns: q, s),
  one diagonal block per VP and four per throat (i,i), (i,j), (j,i), (j,j); its topology is
  built once per network (warp.sparse triplet map) and its values refilled in place;
- BiCGSTAB (bicgstab.py, our own), right-preconditioned by the inverse of each VP's diagonal
  block (block Jacobi, zero-safe; or, with ``preconditioner="amg"``, by an aggregation AMG
  V-cycle, amg.py; or, with ``"cpr"``, by a two-stage CPR: an AMG V-cycle on the decoupled
  pressure equations, then block Gauss-Seidel on J, cpr.py), stops at a relative residual
  ``linear_tol`` or after ``linear_maxiter`` iterations (inexact Newton: the line search and
  the outer residual test are unchanged, and the mass update is conservative whatever the
  linear accuracy); where it stalls, that iteration is solved by a sparse LU of J on the host (``fallbacks``);
- where the iterate holds no gas (``liquid_solve``; vp_residual's gas flag), the same solve on
  the liquid rows' q block alone (LiquidSolve: scalars, a quarter of the matrix), ds = 0;
- the norms of the residual (largest above its round-off floor, rms, rms at the base point's
  scaling, largest |q|, the gas flag) are one reduction kernel (launch_rows); Newton reads those five numbers per
  iteration and per line-search trial. The linear solve's iteration count, residual, tolerance
  and dx's finite flag come back with its first trial's norms, in the same read-back (the
  first trial is launched before the host knows whether BiCGSTAB converged, and redone after
  the host LU where it did not). With the device loop of ``DeviceSystem`` the whole solve is
  one captured graph; else BiCGSTAB reads its state every few iterations. Nothing else crosses.
The Newton iterate is float64 whatever the state's precision, as on the host.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import warp as wp
import warp.sparse as wsp
from scipy.sparse.linalg import splu

from .amg import AMGPreconditioner
from .cpr import CPRPreconditioner
from .blockops import safe_inverse, to_scipy
from .bicgstab import BiCGSTAB
from .fluxes import host_conductances
from .launches import Launches
from .newton_common import (
    DS_CHOP,
    MAX_NEWTON,
    PRECONDITIONERS,
    ROUNDOFF,
    Norms,
    StepFailed,
    conservative_update,
    newton_solve,
)
from .laws import make_flow_laws
from .newton_kernels import (
    JACOBIAN,
    JACOBIAN_AND_DIAGONAL,
    NO_JACOBIAN,
    face_eval,
    row_scales,
    throat_eval,
    vp_residual,
    vp_start,
)

wp.set_module_options({"enable_backward": False})

CURRENT, TRIAL = 0, 1  # DeviceSystem's two buffer sets: the current iterate's, a line-search trial's
REDUCE_BLOCK = 256  # threads a block of the reductions on cuda (launch_rows)
REPORT = 10  # where DeviceSystem.norms holds the linear solve's report (3 values) and finite flag (1)
NORMS = REPORT + 4


@wp.kernel
def invert_blocks(diag: wp.array(dtype=wp.mat22d), inv: wp.array(dtype=wp.mat22d)):
    """Block-Jacobi: inverse of each 2 x 2 diagonal block (identity where singular)."""
    i = wp.tid()
    inv[i] = safe_inverse(diag[i])


@wp.kernel
def apply_blocks(
    inv: wp.array(dtype=Any),
    x: wp.array(dtype=Any),
    y: wp.array(dtype=Any),
    z: wp.array(dtype=Any),
    alpha: wp.float64,
    beta: wp.float64,
):
    i = wp.tid()
    z[i] = alpha * (inv[i] * x[i]) + beta * y[i]


@wp.kernel
def newton_update(
    # Data in:
    q: wp.array(dtype=wp.float64),
    s: wp.array(dtype=wp.float64),
    dx: wp.array(dtype=wp.vec2d),
    lam: wp.float64,
    dq_max: wp.float64,
    ds_max: wp.float64,
    # Data out:
    qt: wp.array(dtype=wp.float64),
    st: wp.array(dtype=wp.float64),
):
    i = wp.tid()
    d = dx[i]
    qt[i] = q[i] + lam * wp.clamp(d[0], -dq_max, dq_max)
    st[i] = wp.clamp(s[i] + lam * wp.clamp(d[1], -ds_max, ds_max), wp.float64(0.0), wp.float64(1.0))


@wp.kernel
def scale_vec(x: wp.array(dtype=wp.vec2d), a: wp.float64, y: wp.array(dtype=wp.vec2d)):
    i = wp.tid()
    y[i] = a * x[i]


@wp.kernel
def finite_check(n: int, x: wp.array(dtype=wp.vec2d), bad: wp.array(dtype=wp.int32)):
    """bad[0] = 1 if an entry of x is not finite (launch_rows)."""
    blk, lane = wp.tid()
    i = blk * wp.block_dim() + lane
    b = int(0)
    if i < n:
        v = x[i]
        if not (wp.isfinite(v[0]) and wp.isfinite(v[1])):
            b = 1
    bb = wp.tile_extract(wp.tile_max(wp.tile(b)), 0)
    if lane == 0 and bb != 0:
        wp.atomic_max(bad, 0, 1)


def launch_rows(L, kernel, n, args):
    """A reduction kernel over n rows (``L``: the caller's Launches), one thread per row: blocks
    of REDUCE_BLOCK threads on cuda, each block's partial reduced as a tile with one atomic per
    block (one thread a block on the CPU, where tile kernels run a thread at a time), so that a
    large network fills the GPU."""
    L.tiled(kernel, n, args, REDUCE_BLOCK if L.device.is_cuda else 1)


@wp.kernel
def take_report(
    rep: wp.array(dtype=wp.float64), bad: wp.array(dtype=wp.int32), first: int, out: wp.array(dtype=wp.float64)
):
    """out[first:first + 4] = BiCGSTAB's report (|r|^2, threshold^2, iterations) and the finite flag."""
    for k in range(3):
        out[first + k] = rep[k]
    out[first + 3] = wp.float64(bad[0])


@wp.kernel
def to_f64(src: wp.array(dtype=Any), dst: wp.array(dtype=wp.float64)):
    i = wp.tid()
    dst[i] = wp.float64(src[i])


@wp.kernel
def from_f64(src: wp.array(dtype=wp.float64), dst: wp.array(dtype=Any)):
    i = wp.tid()
    dst[i] = type(dst[i])(src[i])


@wp.kernel
def split_flux(src: wp.array(dtype=wp.vec2d), dst_l: wp.array(dtype=Any), dst_g: wp.array(dtype=Any)):
    i = wp.tid()
    v = src[i]
    dst_l[i] = type(dst_l[i])(v[0])
    dst_g[i] = type(dst_g[i])(v[1])


class DeviceSystem:
    """Device arrays of one network's Newton: geometry, the J topology, the linear solver and
    the work buffers. ``refresh_geometry()`` when h or L change in place (V is read each step).
    ``device_loop``: BiCGSTAB's convergence test on the device, the whole solve one captured
    graph (None: where the CUDA driver supports conditional graph nodes; False: tested on the
    host every few iterations, for comparison; bicgstab.py)."""

    def __init__(
        self,
        m,
        newton_tol=1e-7,
        linear_tol=1e-6,
        linear_maxiter=500,
        preconditioner="jacobi",
        device_loop=None,
        amg_precision="float32",
        liquid_solve=True,
    ):
        if preconditioner not in PRECONDITIONERS:
            raise ValueError(f"preconditioner must be one of {PRECONDITIONERS}, got {preconditioner!r}")
        self.m = m
        self.preconditioner = preconditioner
        dev = m.device
        n, nt, nf = m.n_pores, m.n_throats, m.n_faces
        self.n, self.nt, self.nf = n, nt, nf
        self.L = Launches(dev)  # the per-step launches, recorded once and replayed (launches.py)
        self.linear_tol, self.linear_maxiter = float(linear_tol), int(linear_maxiter)
        f64 = wp.float64
        # float64 copies of the channels' geometry (refresh_geometry) and the reservoirs (gauge Pa, liquid fraction)
        self.throat_conductance = wp.zeros(nt, dtype=f64, device=dev)  # k = h^3 t_z / (12 L), m^3
        self.throat_aperture = wp.zeros(nt, dtype=f64, device=dev)
        self.face_conductance = wp.zeros(nf, dtype=f64, device=dev)  # 0 where sealed
        self.face_aperture = wp.zeros(nf, dtype=f64, device=dev)
        self.refresh_geometry()
        fq = m.face_pressure.numpy().astype(np.float64)
        self.face_pressure = wp.array(fq, dtype=f64, device=dev)
        self.face_fraction = wp.array(m.face_liquid_fraction.numpy().astype(np.float64), dtype=f64, device=dev)
        open_ = m.face_open.numpy() != 0
        self.face_pressure_max = float(np.max(np.abs(fq[open_]))) if open_.any() else 0.0
        self.laws = make_flow_laws(m)
        z = lambda shape, dtype=f64: wp.zeros(shape, dtype=dtype, device=dev)  # noqa: E731
        # per VP: V and the phase masses at the step's start (load); the rows' scales of R (scl, scg:
        # 1 / (rho V)) and of J (jscl, jscg: the same over the compressibility C)
        self.V, self.ml0, self.mg0, self.scl, self.scg, self.jscl, self.jscg = (z(n) for _ in range(7))
        # the iterate (q gauge Pa, s) and a line-search trial (qt, st); C at the base point of the line
        # search, at the iterate and at the trial; each VP's residual as a pressure error (Pa)
        self.q, self.s, self.qt, self.st = (z(n) for _ in range(4))
        self.c_base, self.c_now, self.c_trial = z(n), z(n), z(n)
        self.err, self.err_t = z(n), z(n)
        # each VP's channels for vp_residual's gather: +-(throat + 1) (+ at its i side), nt + face + 1
        tpi, tpj = m.throat_i.numpy().astype(np.int64), m.throat_j.numpy().astype(np.int64)
        fpi = m.face_pore.numpy().astype(np.int64)
        owner = np.concatenate([tpi, tpj, fpi])
        code = np.concatenate([np.arange(1, nt + 1), -np.arange(1, nt + 1), nt + 1 + np.arange(nf)])
        order = np.argsort(owner, kind="stable")
        self.inc = wp.array(code[order].astype(np.int32), dtype=wp.int32, device=dev)
        self.inc_off = wp.array(
            np.concatenate([[0], np.cumsum(np.bincount(owner, minlength=n))]).astype(np.int32),
            dtype=wp.int32,
            device=dev,
        )
        self.rhs, self.rhs_t, self.dx = z(n, wp.vec2d), z(n, wp.vec2d), z(n, wp.vec2d)
        self.tflux, self.tflux_t = z(nt, wp.vec2d), z(nt, wp.vec2d)
        self.fflux, self.fflux_t = z(nf, wp.vec2d), z(nf, wp.vec2d)
        self.diag, self.inv = z(n, wp.mat22d), z(n, wp.mat22d)
        # vp_residual's 5 norms of buffer sets 0 and 1, then the last linear solve's report (|r|^2,
        # threshold^2, iterations) and its finite flag (nonzero: dx not finite): one read-back takes them all
        self.norms = z(NORMS)
        self._norms = [self.norms[0:5], self.norms[5:10]]
        self._first = [0, 5]  # where buffer sets 0 and 1 start in norms (swap exchanges them)
        # where the evaluated iterate holds no gas (vp_residual's norms[4]): per buffer set (0, 1)
        self.gas_free = [False, False]
        self.liquid_solve = bool(liquid_solve)
        self.liquid = None  # LiquidSolve, built at the first gas-free solve
        self.liquid_solves = 0  # Newton iterations solved on the liquid rows alone
        self.bad = z(1, wp.int32)
        self.nblocks = n + 4 * nt + nf
        self.blocks = z(self.nblocks, wp.mat22d)
        # J topology: VP diagonals, four blocks per throat, one diagonal block per face
        ti = m.throat_i.numpy().astype(np.int32)
        tj = m.throat_j.numpy().astype(np.int32)
        fp = m.face_pore.numpy().astype(np.int32)
        idx = np.arange(n, dtype=np.int32)
        rows = np.concatenate([idx, np.stack([ti, ti, tj, tj], 1).ravel(), fp])
        cols = np.concatenate([idx, np.stack([ti, tj, ti, tj], 1).ravel(), fp])
        self.A = wsp.bsr_zeros(n, n, wp.mat22d, device=dev)
        self.t_rows, self.t_cols = (
            wp.array(rows, dtype=wp.int32, device=dev),
            wp.array(cols, dtype=wp.int32, device=dev),
        )
        self.tmap = wsp.bsr_set_from_triplets(
            self.A, self.t_rows, self.t_cols, self.blocks, prune_numerical_zeros=False, build_mapping=True
        )
        self._amg = None  # the 2 x 2 system's AMG: built at first use (``amg``)
        self._cpr = None  # the CPR: built at first use (``cpr``)
        self.amg_precision = amg_precision
        # convergence test: on the device where the driver has conditional graph nodes (the whole
        # solve is then one graph, captured once, replayed per Newton iteration: checked_solve),
        # else on the host every few iterations (AMG converges in a few: test more often)
        supported = bool(wp.get_device(dev).is_cuda and wp.is_conditional_graph_supported())
        self.device_loop = supported if device_loop is None else bool(device_loop) and supported
        self.host_check_every = 10 if preconditioner == "jacobi" else 2
        # J dx = -R in pascals: stop at linear_tol x |R| or at a tenth of Newton's tolerance (solve())
        self.b = z(n, wp.vec2d)  # the solver's own right-hand side (its CUDA graph keeps the arrays it was built on)
        self.atol = 0.1 * newton_tol * m.p0
        self.solver = self._make_solver() if n else None
        self.linear_iterations = 0  # BiCGSTAB iterations so far
        self.newton_iterations = 0  # of the last device_implicit_step (the iterations it did, failed or not)
        self.linear_solves = 0  # = Newton iterations so far
        self.predicted_starts = 0  # steps that started Newton from the predictor's iterate
        self.fallbacks = 0  # of those, solved on the host because BiCGSTAB stalled

    def refresh_geometry(self):
        """Apertures and conductances from the model (they change in place when the skeleton
        moves; the topology, and with it J's, does not)."""
        m = self.m
        tk, fk = host_conductances(m)
        self.throat_conductance.assign(tk)
        self.face_conductance.assign(fk)
        self.throat_aperture.assign(m.throat_aperture.numpy().astype(np.float64))
        self.face_aperture.assign(m.face_aperture.numpy().astype(np.float64))

    @property
    def amg(self):
        """The AMG of the 2 x 2 system (None with block Jacobi), built at first use: a network
        without gas only ever needs the liquid rows' (both share the aggregates, built once)."""
        if self._amg is None and self.preconditioner == "amg" and self.n:
            m = self.m
            other = self.liquid.amg if self.liquid is not None else None
            self._amg = AMGPreconditioner(
                self.A,
                m.throat_i.numpy(),
                m.throat_j.numpy(),
                self.throat_conductance.numpy(),
                row_scales=(self.jscl, self.jscg),
                precision=self.amg_precision,
                labels=other.labels if other is not None else None,
            )
        return self._amg

    @property
    def cpr(self):
        """The CPR preconditioner (None unless ``cpr``), built at first use; its pressure AMG
        shares the aggregates of the liquid rows' AMG."""
        if self._cpr is None and self.preconditioner == "cpr" and self.n:
            other = self.liquid.amg if self.liquid is not None else None
            self._cpr = CPRPreconditioner(self, labels=other.labels if other is not None else None)
        return self._cpr

    def load(self, d, dt):
        """Copy the step's start (masses, q, s, V) into float64 and set the row scales."""
        n = self.n
        for src, dst in (
            (d.vp_liquid_mass, self.ml0),
            (d.vp_gas_mass, self.mg0),
            (d.vp_pressure, self.q),
            (d.vp_saturation, self.s),
            (d.vp_volume, self.V),
        ):
            self.L.launch(to_f64, n, [src, dst])
        self.L.launch(row_scales, n, [self.V, self.laws, self.scl, self.scg])
        self.dt = wp.float64(dt)

    def evaluate(self, q, s, wet, *, jacobian, into, read=True):
        """Fluxes, residuals and norms at (q, s) into the buffer set ``into`` (CURRENT or TRIAL);
        with ``jacobian`` also the blocks of J and their inverses. Returns the Norms
        (``read_norms``), or with ``read`` False nothing: the host does not wait for it."""
        m, n, c, dt = self.m, self.n, self.laws, self.dt
        tflux, fflux, rhs, err, c_now = (
            (self.tflux, self.fflux, self.rhs, self.err, self.c_now)
            if into == CURRENT
            else (self.tflux_t, self.fflux_t, self.rhs_t, self.err_t, self.c_trial)
        )
        # the AMG has its own diagonal blocks (CPR's stage 2 reads diag and inv, as block Jacobi)
        j = NO_JACOBIAN if not jacobian else JACOBIAN if self.preconditioner == "amg" else JACOBIAN_AND_DIAGONAL
        L = self.L
        L.launch(vp_start, n, [q, s, self.V, self.scl, self.scg, c, j, self.jscl, self.jscg, self.blocks, self.diag])
        if self.nt:
            L.launch(
                throat_eval,
                self.nt,
                [
                    m.throat_i,
                    m.throat_j,
                    self.throat_aperture,
                    self.throat_conductance,
                    self.jscl,
                    self.jscg,
                    c,
                    dt,
                    n,
                    j,
                    q,
                    s,
                    wet,
                    tflux,
                    self.blocks,
                    self.diag,
                ],
            )
        norms = self._norms[into]
        norms.zero_()
        if self.nf:
            L.launch(
                face_eval,
                self.nf,
                [
                    m.face_pore,
                    m.face_open,
                    self.face_aperture,
                    self.face_conductance,
                    self.face_pressure,
                    self.face_fraction,
                    self.jscl,
                    self.jscg,
                    c,
                    dt,
                    n + 4 * self.nt,
                    j,
                    q,
                    s,
                    wet,
                    fflux,
                    self.blocks,
                    self.diag,
                    norms,
                ],
            )
        launch_rows(
            L,
            vp_residual,
            n,
            [
                n,
                c,
                wp.float64(ROUNDOFF),
                dt,
                q,
                s,
                self.V,
                self.ml0,
                self.mg0,
                self.scl,
                self.scg,
                self.inc_off,
                self.inc,
                self.nt,
                tflux,
                fflux,
                self.c_base,
                wet,
                rhs,
                err,
                c_now,
                norms,
            ],
        )
        if jacobian and self.preconditioner != "amg":  # block Jacobi and CPR's stage 2 (the AMG has its own inverses)
            L.launch(invert_blocks, n, [self.diag, self.inv])
        return self.read_norms(into) if read else None

    def read_norms(self, buffers, v=None):
        """The last evaluation's norms of buffer set ``buffers`` (CURRENT or TRIAL; one
        read-back, or from ``v``, the whole norms array read once): largest residual above
        round-off, rms, rms at the base point's scaling, largest |q| (Norms); sets ``gas_free``."""
        v = self._norms[buffers].numpy() if v is None else v[self._first[buffers] : self._first[buffers] + 5]
        n = max(self.n, 1)
        self.gas_free[buffers] = bool(v[4] == 0.0)
        return Norms(float(v[0]), float(np.sqrt(v[1] / n)), float(np.sqrt(v[2] / n)), float(v[3]))

    def swap(self):
        """The trial becomes the current iterate."""
        self.q, self.qt = self.qt, self.q
        self.s, self.st = self.st, self.s
        self.tflux, self.tflux_t = self.tflux_t, self.tflux
        self.fflux, self.fflux_t = self.fflux_t, self.fflux
        self.rhs, self.rhs_t = self.rhs_t, self.rhs
        self.err, self.err_t = self.err_t, self.err
        self.c_now, self.c_trial = self.c_trial, self.c_now
        self.gas_free.reverse()
        self._norms.reverse()
        self._first.reverse()

    def solve(self, tol):
        """dx = J^-1 rhs by BiCGSTAB (block Jacobi) to linear_tol x |rhs| or a tenth of the
        Newton tolerance ``tol`` (Pa); where BiCGSTAB stalls, by a sparse LU of J on the host
        (``fallbacks`` counts those). Returns (BiCGSTAB iterations, its residual in Pa). Where the
        iterate holds no gas (``gas_free``), the liquid rows alone (LiquidSolve): the same dq, ds = 0.
        ``launch_solve`` and ``finish_solve`` are its two halves: device_implicit_step launches
        the first line-search trial between them, so that one read-back serves both."""
        self.launch_solve(tol)
        return self.finish_solve(self.norms.numpy())

    def launch_solve(self, tol):
        """The solve's launches, dx scaled back and checked: nothing read back."""
        # the solver's absolute floor was fixed at 0.1 newton_tol p0: scale the system so that it is 0.1 tol
        self._sigma = sigma = self.atol / (0.1 * tol)
        if self.liquid_solve and self.gas_free[CURRENT]:
            if self.liquid is None:
                self.liquid = LiquidSolve(self)
            self.liquid_solves += 1
            h = self.liquid
            h.launch_solve(sigma)
        else:
            h = self
            wsp.bsr_set_from_mapped_values(self.A, self.tmap, self.blocks)
            if self.amg is not None:
                self.amg.update()
            if self.cpr is not None:
                self.cpr.update()
            self.L.launch(scale_vec, self.n, [self.rhs, wp.float64(sigma), self.b])
            checked_solve(self)
            self.L.launch(scale_vec, self.n, [self.dx, wp.float64(1.0 / sigma), self.dx])
        self._solved = h  # the system solved: its solver's report (checked_solve may have remade it), its host LU
        self._check(h.solver.rep)

    def _check(self, rep):
        """dx's finite flag and the solve's report ``rep`` into norms (launches only)."""
        self.bad.zero_()
        launch_rows(self.L, finite_check, self.n, [self.n, self.dx, self.bad])
        self.L.launch(take_report, 1, [rep, self.bad, REPORT, self.norms])

    def finish_solve(self, v):
        """The launched solve's outcome from ``v``, the norms array read back after it: where
        BiCGSTAB stalled, dx by the host LU instead (then checked again, one more read-back).
        Raises StepFailed on a non-finite dx; (iterations, residual in Pa)."""
        r2, t2, it, bad = v[REPORT : REPORT + 4]
        it, res, atol = int(it), float(r2) ** 0.5, float(t2) ** 0.5
        ok = res <= atol
        self.fell_back = not ok
        if not ok:  # stalled
            self._solved.host_solve()
            self._check(self._solved.solver.rep)
            bad = self.norms.numpy()[REPORT + 3]
        self.linear_iterations += it
        self.linear_solves += 1
        self.fallbacks += 0 if ok else 1
        if bad:
            raise StepFailed("Newton: non-finite update (iterative linear solve)")
        return it, res / self._sigma

    def host_solve(self):
        """dx by scipy's sparse LU of the device's J (copied to the host)."""
        self.dx.assign(host_lu(self.A, self.rhs.numpy().reshape(-1)).reshape(self.n, 2))

    def _make_solver(self):
        return make_solver(self, self)


def precondition(h, x, z):
    """z = M^-1 x for the system ``h`` (DeviceSystem or LiquidSolve): its CPR (cpr.py), one
    V-cycle of its AMG, or its block (or scalar) Jacobi inverses ``h.inv``."""
    if h.cpr is not None:
        h.cpr.apply(x, z)
    elif h.amg is not None:
        h.amg.matvec(x, z, z, 1.0, 0.0)
    else:
        h.L.launch(apply_blocks, h.A.nrow, [h.inv, x, z, z, wp.float64(1.0), wp.float64(0.0)])


def make_solver(ws, h):
    """BiCGSTAB on ``h``'s A, b, dx and preconditioner with ``ws``'s (a DeviceSystem's) tolerances."""
    return BiCGSTAB(
        h.A,
        functools.partial(precondition, h),
        h.b,
        h.dx,
        tol=ws.linear_tol,
        atol=ws.atol,
        maxiter=ws.linear_maxiter,
        device_loop=h.device_loop,
        check_every=ws.host_check_every,
    )


def host_lu(A, rhs):
    """A x = rhs by scipy's sparse LU of a warp BSR matrix (2 x 2 blocks or scalars; rhs flat)."""
    try:
        return splu(to_scipy(A).tocsc(), permc_spec="COLAMD").solve(np.asarray(rhs, dtype=np.float64))
    except RuntimeError as exc:  # singular
        raise StepFailed(f"Newton: singular Jacobian ({exc})") from None


def checked_solve(h):
    """BiCGSTAB ``h.solver`` on its b into ``h.dx`` from dx = 0 (its report left on the device,
    ``solver.rep``). With the device loop, the call that captures the solve's graph (the second)
    checks itself: the graph's dx must be the host loop's to 1e-9 (relative) in the same
    iterations, else (or where the driver cannot capture it) the host loop is used from then on
    (``h.device_loop`` False, ``h.solver`` remade by ``h._make_solver()``)."""
    sv = h.solver
    if sv.device_loop and sv.graph is None and sv.calls >= 1:
        try:
            sv.solve()  # captures the graph, replays it
            it, dx = int(sv.iterations.numpy()[0]), h.dx.numpy()
            sv.host_loop()
            ok = int(sv.iterations.numpy()[0]) == it and np.allclose(
                h.dx.numpy(), dx, rtol=1e-9, atol=1e-9 * float(np.abs(dx).max())
            )
        except Exception:  # a driver that cannot capture it
            ok = False
        if not ok:
            h.device_loop = False
            h.solver = sv = h._make_solver()
            sv.solve()
    else:
        sv.solve()


@wp.kernel
def liquid_entries(blocks: wp.array(dtype=wp.mat22d), out: wp.array(dtype=wp.float64)):
    """The liquid rows' q entries of J's triplet blocks."""
    k = wp.tid()
    out[k] = blocks[k][0, 0]


@wp.kernel
def liquid_rhs(rhs: wp.array(dtype=wp.vec2d), a: wp.float64, b: wp.array(dtype=wp.float64)):
    i = wp.tid()
    b[i] = a * rhs[i][0]


@wp.kernel
def liquid_dx(x: wp.array(dtype=wp.float64), a: wp.float64, dx: wp.array(dtype=wp.vec2d)):
    i = wp.tid()
    dx[i] = wp.vec2d(a * x[i], wp.float64(0.0))


@wp.kernel
def liquid_inverse(diag: wp.array(dtype=wp.mat22d), inv: wp.array(dtype=wp.float64)):
    i = wp.tid()
    inv[i] = safe_inverse(diag[i][0, 0])


class LiquidSolve:
    """Newton's linear solve on the liquid rows alone, where the iterate holds no gas (every VP
    saturated, wet and without gas mass, no open gas face: vp_residual's gas norm is 0). Then
    J's gas rows are only their diagonal -rho_g V (ds = 0 whatever dq), R_g = 0, and the liquid
    rows' q columns are a scalar system of one unknown a VP: dq as the 2 x 2 system gives it,
    for a quarter of the matrix and half the vectors (the V-cycles' traffic). The same J
    triplets (their liquid-q entries), BiCGSTAB and preconditioner kind (the AMG on the same
    aggregates as the 2 x 2 one), its own graphs; the host LU where BiCGSTAB stalls."""

    def __init__(self, ws):
        self.ws, dev, n = ws, ws.m.device, ws.n
        self.L = Launches(dev)
        self.vals = wp.zeros(ws.nblocks, dtype=wp.float64, device=dev)
        self.A = wsp.bsr_zeros(n, n, wp.float64, device=dev)
        self.tmap = wsp.bsr_set_from_triplets(
            self.A, ws.t_rows, ws.t_cols, self.vals, prune_numerical_zeros=False, build_mapping=True
        )
        self.b, self.dx = wp.zeros(n, dtype=wp.float64, device=dev), wp.zeros(n, dtype=wp.float64, device=dev)
        self.inv = wp.zeros(n, dtype=wp.float64, device=dev)
        self.cpr = None  # the scalar liquid rows take the AMG where the 2 x 2 system takes CPR
        self.amg = None
        if ws.preconditioner in ("amg", "cpr"):  # (gas-free, the q rows are what CPR's first stage solves)
            m = ws.m
            other = ws._amg or ws._cpr
            self.amg = AMGPreconditioner(
                self.A,
                m.throat_i.numpy(),
                m.throat_j.numpy(),
                ws.throat_conductance.numpy(),
                row_scales=(ws.jscl, ws.jscg),
                precision=ws.amg_precision,
                labels=other.labels if other is not None else None,
            )
        self.device_loop = ws.device_loop
        self.solver = self._make_solver()

    def _make_solver(self):
        return make_solver(self.ws, self)

    def launch_solve(self, sigma):
        """dq into ws.dx (ds = 0) from ws.rhs and ws.blocks (J at the iterate, jac set), b scaled
        by sigma; the report stays on the device (DeviceSystem.finish_solve reads it, and solves
        on the host where BiCGSTAB stalled)."""
        ws, L, n = self.ws, self.L, self.ws.n
        L.launch(liquid_entries, ws.nblocks, [ws.blocks, self.vals])
        wsp.bsr_set_from_mapped_values(self.A, self.tmap, self.vals)
        if self.amg is not None:
            self.amg.update()
        else:
            L.launch(liquid_inverse, n, [ws.diag, self.inv])
        L.launch(liquid_rhs, n, [ws.rhs, wp.float64(sigma), self.b])
        checked_solve(self)
        L.launch(liquid_dx, n, [self.dx, wp.float64(1.0 / sigma), ws.dx])

    def host_solve(self):
        """ws.dx by scipy's sparse LU of the liquid rows (ds = 0)."""
        ws = self.ws
        ws.dx.assign(np.stack([host_lu(self.A, ws.rhs.numpy()[:, 0]), np.zeros(ws.n)], axis=1))


class DeviceNewton:
    """The device backend of newton_common.newton_solve for one step of dt on the DeviceSystem
    ``ws`` (``wet``: the frozen wet flags, an int32 device array; ``warm``, ``predict``:
    device_implicit_step's). The iterate and the trial are ws's two buffer sets; the first
    line-search trial of an iteration is launched on the solve's dx before the solve's report
    is read, so that one read-back serves both (redone after the host LU where BiCGSTAB stalled)."""

    def __init__(self, m, d, dt, ws, wet, warm=None, predict=None):
        self.m, self.system, self.wet, self.warm, self.predict = m, ws, wet, warm, predict
        self.n = m.n_pores
        ws.load(d, dt)

    def start(self):
        ws, n, wet = self.system, self.n, self.wet
        if self.warm is not None and n:
            ws.L.launch(warm_start, n, [*self.warm, wet, ws.q, ws.s])
        if self.predict is not None and n:
            # the predicted start in the trial buffers; taken where its largest residual is smaller
            wet_last, q_last, ratio = self.predict
            wp.copy(ws.qt, ws.q)
            wp.copy(ws.st, ws.s)
            ws.L.launch(predict_pressure, n, [wet_last, q_last, wet, wp.float64(ratio), ws.qt])
            # both launched, then one read-back of both
            ws.evaluate(ws.q, ws.s, wet, jacobian=False, into=CURRENT, read=False)
            ws.evaluate(ws.qt, ws.st, wet, jacobian=True, into=TRIAL, read=False)
            both = ws.norms.numpy()
            start = ws.read_norms(TRIAL, both)
            if start.largest < ws.read_norms(CURRENT, both).largest:
                ws.swap()
                ws.predicted_starts += 1
            else:
                start = ws.evaluate(ws.q, ws.s, wet, jacobian=True, into=CURRENT)
        else:
            start = ws.evaluate(ws.q, ws.s, wet, jacobian=True, into=CURRENT)
        self.dq_max = 0.5 * (self.m.p0 + start.q_max + ws.face_pressure_max)
        return start

    def worst_vp(self):
        return int(np.argmax(self.system.err.numpy()))

    def solve(self, tol):
        ws = self.system
        ws.launch_solve(tol)
        wp.copy(ws.c_base, ws.c_now)  # the line search's merit keeps the scaling of its base point
        self._solve_read = False

    def _update(self, lam):
        ws = self.system
        ws.L.launch(
            newton_update,
            self.n,
            [ws.q, ws.s, ws.dx, wp.float64(lam), wp.float64(self.dq_max), wp.float64(DS_CHOP), ws.qt, ws.st],
        )

    def trial(self, lam):
        # every trial also assembles J: the last one is the next iterate, whose J is then ready
        ws, wet = self.system, self.wet
        self._update(lam)
        if self._solve_read:
            return ws.evaluate(ws.qt, ws.st, wet, jacobian=True, into=TRIAL)
        self._solve_read = True
        ws.evaluate(ws.qt, ws.st, wet, jacobian=True, into=TRIAL, read=False)
        v = ws.norms.numpy()
        ws.finish_solve(v)
        if ws.fell_back:  # BiCGSTAB stalled, dx came from the host LU: the trial again
            self._update(lam)
            return ws.evaluate(ws.qt, ws.st, wet, jacobian=True, into=TRIAL)
        return ws.read_norms(TRIAL, v)

    def accept(self):
        self.system.swap()

    def write_state(self, d):
        ws, m, L = self.system, self.m, self.system.L
        if m.n_throats:
            L.launch(split_flux, m.n_throats, [ws.tflux, d.throat_flux_liquid, d.throat_flux_gas])
        if m.n_faces:
            L.launch(split_flux, m.n_faces, [ws.fflux, d.face_flux_liquid, d.face_flux_gas])
        L.launch(from_f64, self.n, [ws.q, d.vp_pressure])  # Newton guess for the EOS


def device_implicit_step(
    m, d, dt, ws, wet, newton_tol=1e-7, max_newton=MAX_NEWTON, accept_tol=0.0, warm=None, predict=None
):
    """implicit_step (implicit.py) with the Newton on the device: ``ws`` a DeviceSystem, ``wet``
    an int32 device array of the frozen wet flags. Raises StepFailed (state untouched).
    ``warm``: (flags of step k-1, of step k, q, s at step k's start) device arrays, Newton's
    first iterate at the VPs whose flags are back to step k-1's (ImplicitRunner's warm_start);
    then ``predict``: (flags of step k, q at step k's start, dt / dt_k), Newton's first pressure
    extrapolated where the flags held, taken where its largest residual is the smaller
    (ImplicitRunner's predictor)."""
    dt = float(dt)
    newton = DeviceNewton(m, d, dt, ws, wet, warm=warm, predict=predict)
    newton_solve(newton, m.p0, m.n_pores, newton_tol=newton_tol, max_newton=max_newton, accept_tol=accept_tol)
    conservative_update(m, d, dt, ws.L, newton)


@wp.kernel
def saturation_change(
    n: int,
    s0: wp.array(dtype=Any),
    s1: wp.array(dtype=Any),
    p: wp.array(dtype=Any),
    weight: wp.array(dtype=wp.float64),
    # Data out:
    out: wp.array(dtype=wp.float64),  # (largest |s1 - s0| x weight, 1 where a pressure is not finite)
):
    """(launch_rows)"""
    blk, lane = wp.tid()
    i = blk * wp.block_dim() + lane
    m = wp.float64(0.0)
    b = int(0)
    if i < n:
        m = wp.abs(wp.float64(s1[i]) - wp.float64(s0[i])) * weight[i]
        if not wp.isfinite(p[i]):
            b = 1
    mb = wp.tile_extract(wp.tile_max(wp.tile(m)), 0)
    bb = wp.tile_extract(wp.tile_max(wp.tile(b)), 0)
    if lane == 0:
        wp.atomic_max(out, 0, mb)
        if bb != 0:
            wp.atomic_max(out, 1, wp.float64(1.0))


@wp.kernel
def update_wet(s: wp.array(dtype=Any), s_wet: wp.float64, s_dry: wp.float64, wet: wp.array(dtype=wp.int32)):
    """Wet flags with hysteresis: wet at s >= s_wet, staying wet until s < s_dry."""
    i = wp.tid()
    si = wp.float64(s[i])
    w = int(0)
    if si >= s_wet or (wet[i] != 0 and si >= s_dry):
        w = 1
    wet[i] = w


@wp.kernel
def warm_start(
    wet_before: wp.array(dtype=wp.int32),
    wet_last: wp.array(dtype=wp.int32),
    q_last: wp.array(dtype=wp.float64),
    s_last: wp.array(dtype=wp.float64),
    wet: wp.array(dtype=wp.int32),
    q: wp.array(dtype=wp.float64),
    s: wp.array(dtype=wp.float64),
):
    """Newton's first iterate: a VP whose flags are back to those of two steps back starts
    from its state at the start of the last step (ImplicitRunner's warm_start)."""
    i = wp.tid()
    if wet[i] == wet_before[i] and wet[i] != wet_last[i]:
        q[i] = q_last[i]
        s[i] = s_last[i]


@wp.kernel
def predict_pressure(
    wet_last: wp.array(dtype=wp.int32),
    q_last: wp.array(dtype=wp.float64),
    wet: wp.array(dtype=wp.int32),
    ratio: wp.float64,
    q: wp.array(dtype=wp.float64),
):
    """Newton's first pressure extrapolated from the last step, where the VP's flag held."""
    i = wp.tid()
    if wet[i] == wet_last[i]:
        q[i] = q[i] + ratio * (q[i] - q_last[i])


class DeviceSteps:
    """What ImplicitRunner needs around a device Newton step, kept on the device: the step's
    DeviceSystem (``system_options``: its keyword arguments), a backup of the state to undo a
    rejected step, the weighted saturation change, the wet flags (``wet``, int32) and the warm
    start's and predictor's history. implicit.HostSteps has the same interface on the host."""

    def __init__(self, m, d, weight, wet, system_options=None):
        self.m, self.d = m, d
        self.system_options = dict(system_options or {})
        self.L = Launches(m.device)
        self.arrays = [d.vp_liquid_mass, d.vp_gas_mass, d.vp_pressure, d.vp_saturation, d.boundary_mass, d.clipped_mass]
        self.backup = [wp.empty_like(a) for a in self.arrays]
        self.weight = wp.array(np.asarray(weight, dtype=np.float64), dtype=wp.float64, device=m.device)
        self.wet = wp.array(np.asarray(wet).astype(np.int32), dtype=wp.int32, device=m.device)
        self.out = wp.zeros(2, dtype=wp.float64, device=m.device)  # saturation_change's (ds, bad): one read-back
        # warm start: flags of steps k-1 and k, q and s at step k's start; remembered steps (0, 1, 2)
        self.h_wet = [wp.zeros_like(self.wet), wp.zeros_like(self.wet)]
        self.h_q = wp.zeros(m.n_pores, dtype=wp.float64, device=m.device)
        self.h_s = wp.zeros(m.n_pores, dtype=wp.float64, device=m.device)
        self.h_count = 0

    @property
    def flags(self):
        """Wet flags (host bool copy)."""
        return self.wet.numpy() != 0

    @flags.setter
    def flags(self, wet):
        self.wet.assign(np.asarray(wet).astype(np.int32))

    def system(self, old):
        """The Newton's DeviceSystem: ``old`` with its geometry refreshed (the same network: J's
        topology and the solver are kept), or a new one."""
        if old is None:
            return DeviceSystem(self.m, **self.system_options)
        old.refresh_geometry()
        return old

    def take(self, dt, system, ratio, warm_start, **opts):
        """device_implicit_step from the warm start's and the predictor's iterates (``ratio``:
        the predictor's dt / dt_last, or None)."""
        device_implicit_step(
            self.m,
            self.d,
            dt,
            system,
            self.wet,
            warm=self.warm_arrays() if warm_start else None,
            predict=self.predict_arrays(ratio),
            **opts,
        )

    def save(self):
        for b, a in zip(self.backup, self.arrays):
            wp.copy(b, a)
        return self.d.step, self.d.time

    def restore(self, saved):
        for b, a in zip(self.backup, self.arrays):
            wp.copy(a, b)
        self.d.step, self.d.time = saved

    def change(self):
        """(largest weighted saturation change since save(), all pressures finite)."""
        n = self.m.n_pores
        if n == 0:
            return 0.0, True
        self.out.zero_()
        launch_rows(
            self.L,
            saturation_change,
            n,
            [n, self.backup[3], self.d.vp_saturation, self.d.vp_pressure, self.weight, self.out],
        )
        ds, bad = self.out.numpy()
        return float(ds), not bool(bad)

    def remember(self):
        """After an accepted step (before its flags are updated): keep its flags and start."""
        if self.m.n_pores == 0:
            return
        self.h_wet.reverse()  # the older buffer takes this step's flags
        wp.copy(self.h_wet[1], self.wet)
        self.L.launch(to_f64, self.m.n_pores, [self.backup[2], self.h_q])
        self.L.launch(to_f64, self.m.n_pores, [self.backup[3], self.h_s])
        self.h_count = min(self.h_count + 1, 2)

    def warm_arrays(self):
        """device_implicit_step's ``warm`` (None until two steps are remembered)."""
        return (self.h_wet[0], self.h_wet[1], self.h_q, self.h_s) if self.h_count >= 2 else None

    def predict_arrays(self, ratio):
        """device_implicit_step's ``predict`` for dt / dt_k = ratio (None: no predictor or no step yet)."""
        return None if ratio is None or self.h_count < 1 else (self.h_wet[1], self.h_q, ratio)

    def history(self):
        """Host copies, as ImplicitRunner.warm_history: (flags k-1 or None, flags k, q, s) or None."""
        if self.h_count == 0:
            return None
        older = self.h_wet[0].numpy() != 0 if self.h_count >= 2 else None
        return older, self.h_wet[1].numpy() != 0, self.h_q.numpy().copy(), self.h_s.numpy().copy()

    def set_history(self, h):
        self.h_count = 0
        if h is None:
            return
        older, last, q, s = h
        self.h_wet[1].assign(np.asarray(last).astype(np.int32))
        self.h_q.assign(np.asarray(q, dtype=np.float64))
        self.h_s.assign(np.asarray(s, dtype=np.float64))
        self.h_count = 1
        if older is not None:
            self.h_wet[0].assign(np.asarray(older).astype(np.int32))
            self.h_count = 2

    def update_wet(self, s_dry):
        self.L.launch(
            update_wet, self.m.n_pores, [self.d.vp_saturation, wp.float64(self.m.s_wet), wp.float64(s_dry), self.wet]
        )
