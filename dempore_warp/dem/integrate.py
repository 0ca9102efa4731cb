"""Leap-frog integration with local non-viscous damping, for free spheres and rigid clumps.

Damping per component (YADE's NewtonIntegrator): F_k <- F_k (1 - alpha sign(F_k v_k)), using the
mid-step velocity. Spheres move in x-y and rotate about z only. Clump members have zero inverse
mass here; their clump integrates the summed force and torque and places them rigidly.
With compensated positions (float32) every position moves by an error-free sum (compensated.py).
"""

from __future__ import annotations

from typing import Any

import warp as wp

from .compensated import advance, two_sum

wp.set_module_options({"enable_backward": False})


@wp.func
def damp(f: Any, v: Any, alpha: Any):
    one = type(f)(1.0)
    if f * v > type(f)(0.0):
        return f * (one - alpha)
    if f * v < type(f)(0.0):
        return f * (one + alpha)
    return f


@wp.kernel
def integrate_spheres(
    # Model:
    inv_mass: wp.array(dtype=Any),
    inv_inertia: wp.array(dtype=Any),
    damping: Any,
    dt: Any,
    compensated: int,
    # Data in:
    force: wp.array(dtype=Any),
    torque: wp.array(dtype=Any),
    # Data in/out:
    x: wp.array(dtype=Any),
    x_lo: wp.array(dtype=Any),
    v: wp.array(dtype=Any),
    theta: wp.array(dtype=Any),
    omega: wp.array(dtype=Any),
):
    i = wp.tid()
    im = inv_mass[i]
    if im == type(im)(0.0):
        return
    f = force[i]
    vi = v[i]
    a = type(f)(damp(f[0], vi[0], damping), damp(f[1], vi[1], damping)) * im
    vi = vi + a * dt
    v[i] = vi
    if compensated == 1:
        hi, lo = advance(x[i], x_lo[i], vi * dt)
        x[i] = hi
        x_lo[i] = lo
    else:
        x[i] = x[i] + vi * dt
    w = omega[i] + damp(torque[i], omega[i], damping) * inv_inertia[i] * dt
    omega[i] = w
    theta[i] = theta[i] + w * dt


@wp.func
def rotate2(a: Any, c: Any, s: Any):
    return type(a)(c * a[0] - s * a[1], s * a[0] + c * a[1])


@wp.kernel
def integrate_clumps(
    # Model:
    clump_start: wp.array(dtype=wp.int32),
    clump_members: wp.array(dtype=wp.int32),
    clump_offset: wp.array(dtype=Any),
    clump_mass: wp.array(dtype=Any),
    clump_inertia: wp.array(dtype=Any),
    damping: Any,
    dt: Any,
    compensated: int,
    # Data in:
    force: wp.array(dtype=Any),
    torque: wp.array(dtype=Any),
    # Data in/out:
    clump_x: wp.array(dtype=Any),
    clump_x_lo: wp.array(dtype=Any),
    clump_v: wp.array(dtype=Any),
    clump_theta: wp.array(dtype=Any),
    clump_omega: wp.array(dtype=Any),
    x: wp.array(dtype=Any),
    x_lo: wp.array(dtype=Any),
    v: wp.array(dtype=Any),
    theta: wp.array(dtype=Any),
    omega: wp.array(dtype=Any),
):
    c = wp.tid()
    xc = clump_x[c]
    f = xc * type(dt)(0.0)
    tq = type(dt)(0.0)
    for k in range(clump_start[c], clump_start[c + 1]):
        m = clump_members[k]
        f = f + force[m]
        tq = tq + torque[m] + (x[m] - xc)[0] * force[m][1] - (x[m] - xc)[1] * force[m][0]
    vc = clump_v[c]
    a = type(f)(damp(f[0], vc[0], damping), damp(f[1], vc[1], damping)) / clump_mass[c]
    vc = vc + a * dt
    xc_lo = clump_x_lo[c]
    if compensated == 1:
        xc, xc_lo = advance(xc, xc_lo, vc * dt)
    else:
        xc = xc + vc * dt
    w = clump_omega[c] + damp(tq, clump_omega[c], damping) / clump_inertia[c] * dt
    th = clump_theta[c] + w * dt
    clump_v[c] = vc
    clump_x[c] = xc
    clump_x_lo[c] = xc_lo
    clump_omega[c] = w
    clump_theta[c] = th
    cs = wp.cos(th)
    sn = wp.sin(th)
    for k in range(clump_start[c], clump_start[c + 1]):
        m = clump_members[k]
        arm = rotate2(clump_offset[k], cs, sn)
        if compensated == 1:
            hi, lo = two_sum(xc, arm)
            x[m] = hi
            x_lo[m] = lo + xc_lo
        else:
            x[m] = xc + arm
        v[m] = vc + type(arm)(-arm[1], arm[0]) * w
        theta[m] = th
        omega[m] = w


@wp.kernel
def move_plates(
    dt: Any,
    compensated: int,
    # Data in/out:
    plate_y: wp.array(dtype=Any),
    plate_lo: wp.array(dtype=Any),
    plate_v: wp.array(dtype=Any),
):
    k = wp.tid()
    if compensated == 1:
        hi, lo = advance(plate_y[k], plate_lo[k], plate_v[k] * dt)
        plate_y[k] = hi
        plate_lo[k] = lo
    else:
        plate_y[k] = plate_y[k] + plate_v[k] * dt


def integrate(m, d):
    p = m.precision
    dt = p.s(m.dt)
    alpha = p.s(m.damping)
    wp.launch(
        integrate_spheres,
        m.n,
        inputs=[m.inv_mass, m.inv_inertia, alpha, dt, m.compensated, d.force, d.torque],
        outputs=[d.x, d.x_lo, d.v, d.theta, d.omega],
        device=m.device,
    )
    if m.n_clumps:
        wp.launch(
            integrate_clumps,
            m.n_clumps,
            inputs=[
                m.clump_start,
                m.clump_members,
                m.clump_offset,
                m.clump_mass,
                m.clump_inertia,
                alpha,
                dt,
                m.compensated,
                d.force,
                d.torque,
            ],
            outputs=[
                d.clump_x,
                d.clump_x_lo,
                d.clump_v,
                d.clump_theta,
                d.clump_omega,
                d.x,
                d.x_lo,
                d.v,
                d.theta,
                d.omega,
            ],
            device=m.device,
        )
    wp.launch(
        move_plates,
        2 * m.n_worlds,
        inputs=[dt, m.compensated],
        outputs=[d.plate_y, d.plate_lo, d.plate_v],
        device=m.device,
    )
