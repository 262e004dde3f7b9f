"""omni.lbfgs.minimize against torch.optim.LBFGS (strong Wolfe), whose algorithm it restates."""
import torch

from omni.lbfgs import minimize


def _rosenbrock(x: torch.Tensor) -> torch.Tensor:
    return (100 * (x[1:] - x[:-1] ** 2) ** 2 + (1 - x[:-1]) ** 2).sum()


def _objective(fn):
    def objective(x):
        x = x.detach().requires_grad_(True)
        loss = fn(x)
        grad, = torch.autograd.grad(loss, x)
        return loss.detach(), grad
    return objective


def _torch_lbfgs(fn, x0, iters):
    x = x0.clone().requires_grad_(True)
    opt = torch.optim.LBFGS([x], lr=1.0, max_iter=iters, max_eval=1 + (3 * iters + 1) // 2, history_size=10,
                            line_search_fn="strong_wolfe", tolerance_grad=1e-10, tolerance_change=1e-14)
    evals = [0]

    def closure():
        opt.zero_grad()
        loss = fn(x)
        loss.backward()
        evals[0] += 1
        return loss

    opt.step(closure)
    return x.detach(), evals[0]


def test_same_path_as_torch_lbfgs_on_rosenbrock():
    x0 = torch.tensor([-1.2, 1.0, -0.5, 0.8, 1.5], dtype=torch.float64)
    for iters in (3, 10, 60):
        ours, n_ours = minimize(_objective(_rosenbrock), x0, iters)
        ref, n_ref = _torch_lbfgs(_rosenbrock, x0, iters)
        assert n_ours == n_ref
        assert torch.allclose(ours, ref, atol=1e-9), (iters, ours, ref)
    assert torch.allclose(ours, torch.ones(5, dtype=torch.float64), atol=1e-6)   # and it converged


def test_shape_kept_input_untouched_and_stop_ends_the_run():
    target = torch.linspace(-1, 1, 12).reshape(1, 3, 4)
    x0 = torch.zeros(1, 3, 4)
    seen = []

    def fn(x):
        seen.append(float(((x.detach() - target) ** 2).sum()))
        return ((x - target) ** 2).sum() + 0.1 * (x ** 4).sum()

    out, evals = minimize(_objective(fn), x0, 50, stop=lambda: seen[-1] < 0.5)
    assert out.shape == (1, 3, 4) and torch.count_nonzero(x0) == 0
    assert seen[-1] < 0.5 and evals == len(seen) and evals < 10
    full, full_evals = minimize(_objective(fn), x0, 50)
    assert full_evals > evals and float(fn(full)) < float(fn(out))
    # a stop that holds at once: one evaluation, the start returned
    same, n = minimize(_objective(fn), x0, 50, stop=lambda: True)
    assert n == 1 and torch.equal(same, x0)
