"""Levenberg-Marquardt for the calibration fits: scipy.optimize.least_squares (MINPACK) with a forward-difference
Jacobian of fixed absolute steps."""
from __future__ import annotations

from typing import Callable

import numpy as np


def numeric_jacobian(fun: Callable[[np.ndarray], np.ndarray], x: np.ndarray, r0: np.ndarray,
                     steps: np.ndarray) -> np.ndarray:
    J = np.empty((len(r0), len(x)))
    for j in range(len(x)):
        xp = x.copy()
        xp[j] += steps[j]
        J[:, j] = (fun(xp) - r0) / steps[j]
    return J


def levenberg_marquardt(fun: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, steps: np.ndarray | None = None,
                        max_iter: int = 100, tol: float = 1e-12, lam0: float = 1e-3) -> tuple[np.ndarray, dict]:
    """Minimises sum(fun(x)**2) with scipy's Levenberg-Marquardt (MINPACK, least_squares method "lm"), the
    Jacobian by forward differences of the given absolute steps. Returns (x, info) with info: cost, iterations
    (function evaluations / (1 + parameters)), covariance (J^T J)^-1 * s^2, rms. lam0 is MINPACK's own."""
    from scipy.optimize import least_squares
    x0 = np.asarray(x0, np.float64)
    steps = np.full(len(x0), 1e-7) if steps is None else np.asarray(steps, np.float64)
    res = least_squares(fun, x0, jac=lambda x: numeric_jacobian(fun, x, fun(x), steps), method="lm",
                        ftol=tol, xtol=tol, gtol=1e-15, max_nfev=max_iter * (len(x0) + 1))
    x, r = res.x, res.fun
    cost = float(r @ r)
    J = numeric_jacobian(fun, x, r, steps)
    dof = max(len(r) - len(x), 1)
    try:
        cov = np.linalg.inv(J.T @ J) * (cost / dof)
    except np.linalg.LinAlgError:
        cov = np.full((len(x), len(x)), np.nan)
    return x, {"cost": cost, "iterations": int(res.nfev), "cov": cov, "rms": float(np.sqrt(cost / max(len(r), 1))),
               "status": res.message}
