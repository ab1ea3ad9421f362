"""Minimisation of the reconstruction energy over per-frame translations and the scene scale.

L-BFGS (scipy's L-BFGS-B, gradients from torch autograd) over ``x = (tau (V, 3) m, s)``; all
terms are vectorised over frames, so one evaluation costs a few milliseconds for hundreds of
frames. Correspondences (Chamfer pairs) are fixed inside one call; the caller alternates
correspondence search and :func:`minimize` (ICP style). (scipy rather than ``torch.optim.LBFGS``:
the same iterations, and no second-long import of torch's compiler at the first optimiser.)
"""

from __future__ import annotations

import numpy as np
import torch

from meshmimic_envs.reconstruct.losses import Problem, total_loss


def evaluate(tau: np.ndarray, s: float, pb: Problem, cfg, terms=None) -> dict:
    """Weighted total and unweighted terms at ``(tau, s)``, as floats."""
    with torch.no_grad():
        total, parts = total_loss(
            torch.as_tensor(tau, dtype=torch.float64),
            torch.tensor(float(s), dtype=torch.float64),
            pb,
            cfg,
            terms,
        )
    return {"total": float(total), **{k: float(v) for k, v in parts.items()}}


def minimize(
    tau0: np.ndarray,
    s0: float,
    pb: Problem,
    cfg,
    *,
    terms=None,
    iters: int = 25,
    optimise_scale: bool = True,
) -> tuple[np.ndarray, float]:
    """L-BFGS on ``sum_k l_k L_k`` from ``(tau0 (V, 3), s0)``; returns the minimiser.

    scipy's L-BFGS-B (at most ``iters`` iterations and ``1.25 iters`` evaluations) with the value
    and gradient of each evaluation from torch autograd in float64.
    """
    from scipy.optimize import minimize as scipy_minimize

    tau_shape = np.shape(tau0)
    n_tau = int(np.prod(tau_shape))

    def value_and_grad(x: np.ndarray) -> tuple[float, np.ndarray]:
        tau = torch.tensor(x[:n_tau].reshape(tau_shape), dtype=torch.float64, requires_grad=True)
        s_val = x[n_tau] if optimise_scale else s0
        s = torch.tensor(float(s_val), dtype=torch.float64, requires_grad=optimise_scale)
        loss, _ = total_loss(tau, s, pb, cfg, terms)
        if not loss.requires_grad:  # no active term depends on the unknowns
            return float(loss), np.zeros_like(x)
        loss.backward()
        grad = [tau.grad.numpy().ravel()]
        if optimise_scale:
            grad.append([float(s.grad) if s.grad is not None else 0.0])
        return float(loss.detach()), np.concatenate(grad)

    x0 = np.asarray(tau0, float).ravel()
    if optimise_scale:
        x0 = np.append(x0, float(s0))
    res = scipy_minimize(
        value_and_grad,
        x0,
        jac=True,
        method="L-BFGS-B",
        options={
            "maxiter": iters,
            "maxfun": int(np.ceil(1.25 * iters)),
            "maxcor": 20,
            "ftol": 1e-12,
            "gtol": 1e-10,
        },
    )
    tau = res.x[:n_tau].reshape(tau_shape).copy()
    return tau, float(res.x[n_tau]) if optimise_scale else float(s0)
