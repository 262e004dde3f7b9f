"""L-BFGS with a strong-Wolfe line search on one flat tensor: the hot loop of spatial guidance.

The algorithm, its constants and its line search are ``torch.optim.LBFGS``'s
(``line_search_fn="strong_wolfe"``, ``lr=1``, tolerances of the caller's choice), rewritten for
the one case guidance has: a single variable, scalars as Python floats, a stop test after every
iteration. Guidance runs it ~600 times per 196-frame sample with a ~2 ms objective; measured on
the bench walk, ``torch.optim.LBFGS`` spent a quarter of the guidance time in its own
bookkeeping (parameter lists, clones, 0-d tensor comparisons) and, called in chunks so the
tolerance could stop it, re-evaluated the objective at the start of every chunk.
"""
from __future__ import annotations

from typing import Callable

import torch

__all__ = ["minimize"]

# torch.optim.LBFGS defaults (strong-Wolfe constants, history length, curvature floor)
_C1, _C2, _MAX_LS, _CURVATURE_MIN = 1e-4, 0.9, 25, 1e-10
HISTORY_SIZE = 10


def minimize(objective: Callable[[torch.Tensor], tuple[float, torch.Tensor]], x: torch.Tensor, max_iter: int,
             stop: Callable[[], bool] | None = None, max_evals: int | None = None,
             tolerance_grad: float = 1e-10, tolerance_change: float = 1e-14) -> tuple[torch.Tensor, int]:
    """Minimise ``objective`` from ``x`` (any shape; not modified): (the minimiser, evaluations).

    ``objective(x) -> (loss, gradient of the shape of x)``. At most ``max_iter`` iterations and
    ``max_evals`` objective evaluations (default 1 + 1.5 · ``max_iter``: a line search now and
    then needs a second or third); ``stop()`` is
    asked after the first evaluation and after every iteration, and ends the run when true (it
    reads what the objective recorded, e.g. the worst keyframe error)."""
    max_evals = 1 + (3 * max_iter + 1) // 2 if max_evals is None else max_evals
    shape = x.shape
    x = x.detach().clone().reshape(-1)

    def evaluate(point: torch.Tensor) -> tuple[float, torch.Tensor]:
        loss, grad = objective(point.view(shape))
        return float(loss), grad.detach().reshape(-1)

    loss, grad = evaluate(x)
    evals = 1
    if (stop is not None and stop()) or float(grad.abs().max()) <= tolerance_grad:
        return x.view(shape), evals
    dirs: list[torch.Tensor] = []     # y_i = g_{i+1} - g_i
    steps: list[torch.Tensor] = []    # s_i = t_i d_i
    rho: list[float] = []
    h_diag = 1.0
    d = t = prev_grad = None
    for n_iter in range(1, max_iter + 1):
        if n_iter == 1:
            d = grad.neg()
        else:
            y = grad - prev_grad
            s = d * t
            ys = float(y.dot(s))
            if ys > _CURVATURE_MIN:
                if len(dirs) == HISTORY_SIZE:
                    dirs.pop(0), steps.pop(0), rho.pop(0)
                dirs.append(y), steps.append(s), rho.append(1.0 / ys)
                h_diag = ys / float(y.dot(y))
            q = grad.neg()
            alpha = [0.0] * len(dirs)
            for i in range(len(dirs) - 1, -1, -1):
                alpha[i] = float(steps[i].dot(q)) * rho[i]
                q.add_(dirs[i], alpha=-alpha[i])
            d = q.mul_(h_diag)
            for i in range(len(dirs)):
                beta = float(dirs[i].dot(d)) * rho[i]
                d.add_(steps[i], alpha=alpha[i] - beta)
        prev_grad, prev_loss = grad, loss
        t = min(1.0, 1.0 / float(grad.abs().sum())) if n_iter == 1 else 1.0
        gtd = float(grad.dot(d))
        if gtd > -tolerance_change:
            break
        loss, grad, t, ls_evals = _strong_wolfe(evaluate, x, t, d, loss, grad, gtd, tolerance_change,
                                                max_ls=max_evals - evals)
        x = x + t * d
        evals += ls_evals
        if (stop is not None and stop()) or evals >= max_evals or float(grad.abs().max()) <= tolerance_grad:
            break
        if float((d * t).abs().max()) <= tolerance_change or abs(loss - prev_loss) < tolerance_change:
            break
    return x.view(shape), evals


def _cubic_interpolate(x1: float, f1: float, g1: float, x2: float, f2: float, g2: float,
                       bounds: tuple[float, float] | None = None) -> float:
    """Minimiser of the cubic through two points with their slopes, clamped to ``bounds``."""
    lo, hi = bounds if bounds is not None else ((x1, x2) if x1 <= x2 else (x2, x1))
    d1 = g1 + g2 - 3 * (f1 - f2) / (x1 - x2)
    d2_square = d1 ** 2 - g1 * g2
    if d2_square < 0:
        return (lo + hi) / 2.0
    d2 = d2_square ** 0.5
    if x1 <= x2:
        pos = x2 - (x2 - x1) * ((g2 + d2 - d1) / (g2 - g1 + 2 * d2))
    else:
        pos = x1 - (x1 - x2) * ((g1 + d2 - d1) / (g1 - g2 + 2 * d2))
    return min(max(pos, lo), hi)


def _strong_wolfe(evaluate, x: torch.Tensor, t: float, d: torch.Tensor, f: float, g: torch.Tensor, gtd: float,
                  tolerance_change: float, max_ls: int = _MAX_LS) -> tuple[float, torch.Tensor, float, int]:
    """torch's ``_strong_wolfe`` (bracketing, then cubic zoom): (loss, gradient, step, evaluations)."""
    max_ls = max(0, min(max_ls, _MAX_LS))
    d_norm = float(d.abs().max())
    f_new, g_new = evaluate(x + t * d)
    evals = 1
    gtd_new = float(g_new.dot(d))
    t_prev, f_prev, g_prev, gtd_prev = 0.0, f, g, gtd
    done = False
    ls_iter = 0
    bracket: list[float] = []
    while ls_iter < max_ls:
        if f_new > f + _C1 * t * gtd or (ls_iter > 1 and f_new >= f_prev):
            bracket, bracket_f, bracket_g, bracket_gtd = [t_prev, t], [f_prev, f_new], [g_prev, g_new], [gtd_prev, gtd_new]
            break
        if abs(gtd_new) <= -_C2 * gtd:
            bracket, bracket_f, bracket_g = [t], [f_new], [g_new]
            done = True
            break
        if gtd_new >= 0:
            bracket, bracket_f, bracket_g, bracket_gtd = [t_prev, t], [f_prev, f_new], [g_prev, g_new], [gtd_prev, gtd_new]
            break
        # extrapolate
        lo, hi = t + 0.01 * (t - t_prev), t * 10
        t_prev, t = t, _cubic_interpolate(t_prev, f_prev, gtd_prev, t, f_new, gtd_new, bounds=(lo, hi))
        f_prev, g_prev, gtd_prev = f_new, g_new, gtd_new
        f_new, g_new = evaluate(x + t * d)
        evals += 1
        gtd_new = float(g_new.dot(d))
        ls_iter += 1
    if ls_iter == max_ls:
        bracket, bracket_f, bracket_g, bracket_gtd = [0.0, t], [f, f_new], [g, g_new], [gtd, gtd_new]

    # zoom: shrink the bracket until the strong Wolfe conditions hold
    insufficient = False
    low, high = (0, 1) if bracket_f[0] <= bracket_f[-1] else (1, 0)
    while not done and ls_iter < max_ls:
        if abs(bracket[1] - bracket[0]) * d_norm < tolerance_change:
            break
        t = _cubic_interpolate(bracket[0], bracket_f[0], bracket_gtd[0], bracket[1], bracket_f[1], bracket_gtd[1])
        top, bottom = max(bracket), min(bracket)
        eps = 0.1 * (top - bottom)
        if min(top - t, t - bottom) < eps:
            if insufficient or t >= top or t <= bottom:
                t = top - eps if abs(t - top) < abs(t - bottom) else bottom + eps
                insufficient = False
            else:
                insufficient = True
        else:
            insufficient = False
        f_new, g_new = evaluate(x + t * d)
        evals += 1
        gtd_new = float(g_new.dot(d))
        ls_iter += 1
        if f_new > f + _C1 * t * gtd or f_new >= bracket_f[low]:
            bracket[high], bracket_f[high], bracket_g[high], bracket_gtd[high] = t, f_new, g_new, gtd_new
            low, high = (0, 1) if bracket_f[0] <= bracket_f[1] else (1, 0)
        else:
            if abs(gtd_new) <= -_C2 * gtd:
                done = True
            elif gtd_new * (bracket[high] - bracket[low]) >= 0:
                bracket[high], bracket_f[high], bracket_g[high], bracket_gtd[high] = (
                    bracket[low], bracket_f[low], bracket_g[low], bracket_gtd[low])
            bracket[low], bracket_f[low], bracket_g[low], bracket_gtd[low] = t, f_new, g_new, gtd_new
    return bracket_f[low], bracket_g[low], bracket[low], evals
