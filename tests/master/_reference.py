"""References for the two-mass test system of tests/master/fmus (MassA + MassB).

The coupled system (x positive in +x, SI units):

    m1 a1 + c1 v1 + k1 x1 = kc (x2 - x1) + cc (v2 - v1)
    m2 a2 + c2 v2 + k2 x2 = -kc (x2 - x1) - cc (v2 - v1)

i.e. M a + C v + K x = 0 with M = diag(m1, m2), K = [[k1 + kc, -kc], [-kc, k2 + kc]],
C = [[c1 + cc, -cc], [-cc, c2 + cc]]. ``newmark`` integrates it monolithically with the
average-acceleration Newmark scheme (the FMUs' integrator, initial acceleration from the
equation of motion); ``exact`` is the closed form z(t) = expm(A t) z0 of the first-order
system z = [x1, x2, v1, v2] (on a uniform grid, stepped with the exact transition matrix).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

DEFAULTS = {"m1": 1.0, "k1": 1.0e3, "c1": 0.0, "m2": 1.0, "k2": 1.0e3, "c2": 0.0,
            "kc": 1.0e3, "cc": 0.0, "x10": 0.0, "v10": 0.0, "x20": 0.0, "v20": 0.0}


def system(p: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """M, C, K (2×2) and z0 = [x1, x2, v1, v2] at t = 0 for parameters ``p``."""
    q = {**DEFAULTS, **p}
    M = np.diag([q["m1"], q["m2"]])
    K = np.array([[q["k1"] + q["kc"], -q["kc"]], [-q["kc"], q["k2"] + q["kc"]]])
    C = np.array([[q["c1"] + q["cc"], -q["cc"]], [-q["cc"], q["c2"] + q["cc"]]])
    z0 = np.array([q["x10"], q["x20"], q["v10"], q["v20"]])
    return M, C, K, z0


def fmu_parameters(p: dict) -> dict[str, dict[str, float]]:
    """The same parameters as per-FMU dicts of MassA ("a") and MassB ("b")."""
    q = {**DEFAULTS, **p}
    return {"a": {"m1": q["m1"], "k1": q["k1"], "c1": q["c1"], "x0": q["x10"], "v0": q["v10"]},
            "b": {"m2": q["m2"], "k2": q["k2"], "c2": q["c2"], "kc": q["kc"], "cc": q["cc"],
                  "x0": q["x20"], "v0": q["v20"]}}


def newmark(p: dict, dt: float, n: int) -> np.ndarray:
    """Monolithic average-acceleration Newmark: displacements (n + 1, 2) at t_k = k·dt."""
    M, C, K, z0 = system(p)
    x, v = z0[:2].copy(), z0[2:].copy()
    a = np.linalg.solve(M, -C @ v - K @ x)
    S_inv = np.linalg.inv(M + 0.5 * dt * C + 0.25 * dt * dt * K)
    out = np.empty((n + 1, 2))
    out[0] = x
    for k in range(1, n + 1):
        xs = x + dt * v + 0.25 * dt * dt * a
        vs = v + 0.5 * dt * a
        a = S_inv @ (-C @ vs - K @ xs)
        x = xs + 0.25 * dt * dt * a
        v = vs + 0.5 * dt * a
        out[k] = x
    return out


def exact(p: dict, dt: float, n: int) -> np.ndarray:
    """Closed-form displacements (n + 1, 2) at t_k = k·dt: z_{k+1} = expm(A dt) z_k."""
    M, C, K, z = system(p)
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Minv @ K, -Minv @ C]])
    Phi = scipy.linalg.expm(A * dt)
    out = np.empty((n + 1, 2))
    out[0] = z[:2]
    for k in range(1, n + 1):
        z = Phi @ z
        out[k] = z[:2]
    return out
