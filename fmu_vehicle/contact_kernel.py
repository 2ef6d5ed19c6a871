"""The wheel–rail contact kernel compiled with numba: the formulas of
:meth:`fmu_vehicle.contact.WheelRailContact.kernel_reference` element by element (Hertz
normal force, Kalker linear creep forces, Shen–Hedrick–Elkins saturation, and their
directional derivatives), one pass over the (D, n) wheel × direction array instead of ~70
numpy calls on it. ``COMPILED`` is False without numba or with ``TTBI_KERNELS=numpy`` in
the environment; the models then call the numpy reference. The tests compare both.
"""

from __future__ import annotations

import math
import os

import numpy as np

try:                                   # pragma: no cover - depends on the environment
    if os.environ.get("TTBI_KERNELS", "").lower() == "numpy":
        raise ImportError("TTBI_KERNELS=numpy")
    from numba import njit
    COMPILED = True
except ImportError:                    # pragma: no cover
    COMPILED = False

_TINY = 1e-300


def _kernel(Xq, Xv, Xr, fwd, der, generalized, derivs):  # pragma: no cover - compiled
    r0_, sl_, atl_, sg_, sgb_, msgb_, msg_, sgbv_ = (fwd[0], fwd[1], fwd[2], fwd[3], fwd[4],
                                                      fwd[5], fwd[6], fwd[7])
    G__, v_, i27_, i3_ = fwd[10], fwd[11], fwd[13], fwd[14]
    mk11_, mk22_, k23_, k33_, mu_ = fwd[15], fwd[16], fwd[17], fwd[18], fwd[19]
    D, n = Xq.shape[1], Xq.shape[2]
    F = np.empty((5 if generalized else 3, D, n))
    dF = np.empty((5, D, n))
    N_out = np.empty((D, n))
    dn_out = np.empty((D, n))
    for d in range(D):
        for j in range(n):
            r0, sl, atl, sg = r0_[d, j], sl_[d, j], atl_[d, j], sg_[d, j]
            sgb, msgb, msg, sgbv = sgb_[d, j], msgb_[d, j], msg_[d, j], sgbv_[d, j]
            G, v, i27, i3 = G__[d, j], v_[d, j], i27_[d, j], i3_[d, j]
            mk11, mk22, k23, k33, mu = (mk11_[d, j], mk22_[d, j], k23_[d, j], k33_[d, j],
                                        mu_[d, j])
            y, z, ph, ps = Xq[0, d, j], Xq[1, d, j], Xq[2, d, j], Xq[3, d, j]
            vy, vph, vps = Xv[0, d, j], Xv[1, d, j], Xv[2, d, j]
            zr, yr, vyr = Xr[0, d, j], Xr[1, d, j], Xr[2, d, j]
            dy = y - yr
            r = r0 + sl * dy
            dlt = atl - sg * ph
            sd, cd = math.sin(dlt), math.cos(dlt)
            dz = z + sgb * ph + (r - r0) - zr
            dn = dz * cd
            x = max(dn, 0.0) / G
            sx = math.sqrt(x)
            N = x * sx
            xi_x = 1.0 - r / r0 - sgbv * vps
            xi_y = (vy - r * vph - vyr) / v - ps
            xi_sp = vps / v - sg * sd / r
            pos = N > 0.0
            Ns = N if pos else 1.0
            n13 = np.cbrt(Ns)
            n23 = n13 ** 2
            f11m = mk11 * n23
            f22m = mk22 * n23
            f23 = k23 * Ns
            f33 = k33 * Ns * n13
            Fxl = f11m * xi_x
            t_y = f22m * xi_y
            w_sp = f23 * xi_sp
            Fyl = t_y - w_sp
            Ft = math.hypot(Fxl, Fyl)
            muN = mu * Ns
            beta = Ft / muN
            small = beta <= 3.0
            if small:
                eps = (beta * i27 - i3) * beta + 1.0
                inv = 1.0
            else:
                inv = 1.0 / beta
                eps = inv
            if not pos:
                eps = 0.0
            Fx = eps * Fxl
            Fyc = eps * Fyl
            Fy = msg * N * sd + Fyc * cd
            Fz = -N * cd - sg * Fyc * sd
            F[0, d, j] = Fx
            F[1, d, j] = Fy
            F[2, d, j] = Fz
            N_out[d, j] = N
            dn_out[d, j] = dn
            u_y = f23 * xi_y
            u_sp = f33 * xi_sp
            Mzl = u_y - u_sp
            Mz = eps * Mzl
            if generalized:
                F[3, d, j] = sgb * Fz - r * Fy
                F[4, d, j] = msgb * Fx + Mz
            if not derivs:
                continue
            C_r, C_dz, C_sph, C_xix = der[0, d, j], der[1, d, j], der[2, d, j], der[3, d, j]
            C_y0, C_yv, C_yr, C_sp0 = der[4, d, j], der[5, d, j], der[6, d, j], der[7, d, j]
            C_sps, Pph, npc = der[8, d, j], der[9, d, j], der[10, d, j]
            two3, four3, t227 = der[11, d, j], der[12, d, j], der[13, d, j]
            N_d = (npc * sx) * (C_dz * cd + C_sph * (dz * sd))
            rho = N_d / Ns
            rho23 = two3 * rho
            xiy_d = C_y0 + C_yv * vph + C_yr * r
            xisp_d = C_sp0 + Pph * (cd / r) + C_sps * (sd / (r * r))
            Fxl_d = rho23 * Fxl + f11m * C_xix
            Fyl_d = (rho23 * t_y - rho * w_sp) + (f22m * xiy_d - f23 * xisp_d)
            Mzl_d = (rho * u_y - (four3 * rho) * u_sp) + (f23 * xiy_d - f33 * xisp_d)
            c = 1.0 / (max(Ft, _TINY) * muN)
            beta_d = (Fxl * c) * Fxl_d + (Fyl * c) * Fyl_d - beta * rho
            if small:
                epsp = t227 * beta - i3
            else:
                epsp = -(inv * inv)
            if not pos:
                epsp = 0.0
            eps_d = epsp * beta_d
            Fx_d = eps_d * Fxl + eps * Fxl_d
            Fyc_d = eps_d * Fyl + eps * Fyl_d
            Mz_d = eps_d * Mzl + eps * Mzl_d
            msd = msg * sd
            Fy_d = msd * N_d + cd * Fyc_d - Pph * Fz
            Fz_d = Pph * Fy - cd * N_d + msd * Fyc_d
            dF[0, d, j] = Fx_d
            dF[1, d, j] = Fy_d
            dF[2, d, j] = Fz_d
            dF[3, d, j] = sgb * Fz_d - r * Fy_d - C_r * Fy
            dF[4, d, j] = msgb * Fx_d + Mz_d
    return F, dF, N_out, dn_out


if COMPILED:
    _compiled = njit(cache=True)(_kernel)


def kernel(Xq: np.ndarray, Xv: np.ndarray, Xr: np.ndarray, fwd: np.ndarray,
           der: np.ndarray, generalized: bool, derivs: bool
           ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray]:
    """(F, dF or None, N, dn) as :meth:`WheelRailContact.kernel_reference` returns them;
    ``fwd`` (20, D, n) and ``der`` (14, D, n) the constants of ``KernelConsts`` stacked
    (``der`` any such array when ``derivs`` is False)."""
    # contiguous operands: one compiled signature (numba compiles one per array layout)
    F, dF, N, dn = _compiled(np.ascontiguousarray(Xq), np.ascontiguousarray(Xv),
                             np.ascontiguousarray(Xr), fwd, der, generalized, derivs)
    return F, (dF if derivs else None), N, dn


# --------------------------------------------------------------------------------------
# The Newton iteration of a vehicle step (fmu_vehicle.model.VehicleModel.trial_step): the
# operations of its numpy loop (VehicleModel._newton_numpy, the reference the tests compare)
# in one call per trial step instead of ~25 numpy calls per iteration. Here, beside the
# contact kernel it calls, because a kernel module imports no other module of the project
# (orchestrator.fmu_runtime.compiled). Arrays (c cars, n = 2·n_wheelsets wheels, D kernel
# directions): car states q0, v0 (c, 31), the predictor's parts dtv0 = dt·v0, ka0 = k_a·a0,
# ga0 = (1 − γ)·a0, the start iterate q; mdiag (c, 31) the diagonal mass, CT, KT (31, 31)
# transposed damping and stiffness, fg (c, 31) gravity; iq (4, D, n), iv (3, D, n),
# ir (3, D, n) flat gather indices of the kernel's inputs (iq[:, 0] also scatters the
# generalized wheel forces to the residual rows); r3 (3, n) the rail inputs; fwd, der the
# contact constants; S (c, 16, 16) the reduced Newton matrix without contact, sS / S_blocks
# (4, 4, n/2) the flat positions in it of the wheelset blocks and S's values there; HP
# (15, 31), GT (16, 15) the body/bogie elimination (fmu_vehicle.model._StepData).

_NB = 15          # body + bogie DOFs of a car (fmu_vehicle.car.WHEELSET_DOF0)


def _newton(q, q0, dtv0, ka0, ga0, v0, c_q, h, gam, mdiag, CT, KT, fg, iq, iv, ir, r3,
            fwd, der, S, sS, S_blocks, HP, GT, tol, max_iter):  # pragma: no cover - compiled
    # scalar loops rather than array expressions: the same operations, compiled in a
    # fraction of the time numba needs for their array forms
    nc, nd = q.shape
    D, n = iq.shape[1], iq.shape[2]
    Xq = np.empty((4, D, n))
    Xv = np.empty((3, D, n))
    Xr = np.empty((3, D, n))
    for k in range(3):
        for d in range(D):
            for j in range(n):
                Xr[k, d, j] = r3.flat[ir[k, d, j]]
    nw2 = n // 2
    q = q.copy()
    a = np.empty((nc, nd))
    v = np.empty((nc, nd))
    R = np.empty((nc, nd))
    Q = np.empty(nc * nd)
    T = np.empty((nc, nd))
    Se = S.copy()
    Sef = Se.reshape(-1)
    rhs = np.empty(16)
    dq = np.empty((nc, nd))
    yes = nc > 0                       # a bool, not a literal True: no second compilation
    big = np.inf
    for it in range(1, max_iter + 1):
        for c in range(nc):
            for i in range(nd):
                ai = (q[c, i] - q0[c, i] - dtv0[c, i]) * c_q - ka0[c, i]
                a[c, i] = ai
                v[c, i] = v0[c, i] + h * (ga0[c, i] + gam * ai)
        for d in range(D):
            for j in range(n):
                for k in range(4):
                    Xq[k, d, j] = q.flat[iq[k, d, j]]
                for k in range(3):
                    Xv[k, d, j] = v.flat[iv[k, d, j]]
        F, dF, N, dn = _compiled(Xq, Xv, Xr, fwd, der, yes, yes)
        Q[:] = 0.0                         # generalized wheel forces, both wheels summed
        for k in range(4):
            for j in range(n):
                Q[iq[k, 0, j]] += F[1 + k, 0, j]
        for c in range(nc):                # R = M a + C v + K q − f_g − Q
            for i in range(nd):
                acc_c = 0.0
                acc_k = 0.0
                for m in range(nd):
                    acc_c += v[c, m] * CT[m, i]
                    acc_k += q[c, m] * KT[m, i]
                R[c, i] = a[c, i] * mdiag[c, i] + acc_c + acc_k - fg[c, i] - Q[c * nd + i]
            for i in range(nd):            # T = R_b · HP
                t = 0.0
                for m in range(_NB):
                    t += R[c, m] * HP[m, i]
                T[c, i] = t
        for r in range(4):
            for cc in range(4):
                for w in range(nw2):
                    Sef[sS[r, cc, w]] = S_blocks[r, cc, w] - (dF[1 + r, cc, 2 * w]
                                                                + dF[1 + r, cc, 2 * w + 1])
        big = 0.0
        for c in range(nc):
            for i in range(16):
                rhs[i] = T[c, i] - R[c, _NB + i]
            dqw = np.linalg.solve(Se[c], rhs)
            for i in range(16):
                dq[c, _NB + i] = dqw[i]
            for i in range(_NB):
                t = 0.0
                for m in range(16):
                    t += dqw[m] * GT[m, i]
                dq[c, i] = T[c, 16 + i] - t
            for i in range(nd):
                q[c, i] += dq[c, i]
                ad = abs(dq[c, i])
                if ad > big or ad != ad:
                    big = ad
        if big < tol or big != big:
            return q, it, big, F, dF, dn, dq
    return q, max_iter + 1, big, F, dF, dn, dq


if COMPILED:
    _compiled_newton = njit(cache=True)(_newton)


def newton(q: np.ndarray, q0: np.ndarray, dtv0: np.ndarray, ka0: np.ndarray,
           ga0: np.ndarray, v0: np.ndarray, c_q: float, h: float, gam: float,
           mdiag: np.ndarray, CT: np.ndarray, KT: np.ndarray, fg: np.ndarray, iq: np.ndarray,
           iv: np.ndarray, ir: np.ndarray, r3: np.ndarray, fwd: np.ndarray, der: np.ndarray,
           S: np.ndarray, sS: np.ndarray, S_blocks: np.ndarray, HP: np.ndarray,
           GT: np.ndarray, tol: float, max_iter: int) -> tuple:
    """Newton until the largest increment is below ``tol`` (or NaN): ``(q, iterations,
    last largest increment, F, dF, dn, last increment)`` with the kernel's outputs at the
    last iterate before its update; iterations = max_iter + 1 when it did not converge."""
    return _compiled_newton(q, q0, dtv0, ka0, ga0, v0, c_q, h, gam, mdiag, CT, KT, fg, iq,
                            iv, ir, r3, fwd, der, S, sS, S_blocks, HP, GT, tol, max_iter)
