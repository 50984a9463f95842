"""A small Levenberg-Marquardt least-squares solver (numeric Jacobian) for the calibration fits."""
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
    """Minimises sum(fun(x)**2). Returns (x, info) with info: cost, iterations, covariance (J^T J)^-1 * s^2."""
    x = np.asarray(x0, np.float64).copy()
    steps = np.full(len(x), 1e-7) if steps is None else np.asarray(steps, np.float64)
    r = fun(x)
    cost = float(r @ r)
    lam = lam0
    it = 0
    for it in range(1, max_iter + 1):
        J = numeric_jacobian(fun, x, r, steps)
        A = J.T @ J
        g = J.T @ r
        improved = False
        for _ in range(20):
            dx = -np.linalg.solve(A + lam * np.diag(np.maximum(np.diag(A), 1e-30)), g)
            xn = x + dx
            rn = fun(xn)
            cn = float(rn @ rn)
            if cn < cost:
                improved = True
                small = cost - cn <= tol * max(cost, 1e-300)
                x, r, cost = xn, rn, cn
                lam = max(lam / 10, 1e-12)
                break
            lam *= 10
        if not improved or small:
            break
    J = numeric_jacobian(fun, x, r, steps)
    dof = max(len(r) - len(x), 1)
    try:
        cov = np.linalg.inv(J.T @ J) * (cost / dof)
    except np.linalg.LinAlgError:
        cov = np.full((len(x), len(x)), np.nan)
    return x, {"cost": cost, "iterations": it, "cov": cov, "rms": float(np.sqrt(cost / max(len(r), 1)))}
