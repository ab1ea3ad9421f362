"""Minimisation of the reconstruction energy over per-frame translations and the scene scale.

L-BFGS (torch, strong-Wolfe line search) over ``x = (tau (V, 3) m, s)``; all terms are vectorised
over frames, so one evaluation costs a few milliseconds for hundreds of frames. Correspondences
(Chamfer pairs) are fixed inside one call; the caller alternates correspondence search and
:func:`minimize` (ICP style).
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
    """L-BFGS on ``sum_k l_k L_k`` from ``(tau0 (V, 3), s0)``; returns the minimiser."""
    tau = torch.tensor(np.asarray(tau0, float), dtype=torch.float64, requires_grad=True)
    s = torch.tensor(float(s0), dtype=torch.float64, requires_grad=optimise_scale)
    params = [tau, s] if optimise_scale else [tau]
    opt = torch.optim.LBFGS(
        params,
        lr=1.0,
        max_iter=iters,
        history_size=20,
        line_search_fn="strong_wolfe",
        tolerance_grad=1e-10,
        tolerance_change=1e-12,
    )

    def closure():
        opt.zero_grad()
        loss, _ = total_loss(tau, s, pb, cfg, terms)
        loss.backward()
        return loss

    opt.step(closure)
    return tau.detach().numpy().copy(), float(s.detach())
