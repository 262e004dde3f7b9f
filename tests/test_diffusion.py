"""Schedule constants, posterior formulas, respacing, samplers, CFG and seeding (spec §3)."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from omni.diffusion import (ClassifierFreeDenoiser, GaussianDiffusion, SamplingCancelled, sample,
                            space_timesteps)


@pytest.fixture(scope="module")
def d() -> GaussianDiffusion:
    return GaussianDiffusion(1000, "cosine")


def test_cosine_schedule_values(d):
    assert d.betas[0] == pytest.approx(4.13e-5, rel=2e-3)
    assert d.betas[999] == pytest.approx(0.999)
    var = np.exp(d.posterior_log_variance_clipped)
    assert var[0] == pytest.approx(2.18e-5, rel=1e-2) and var[1] == pytest.approx(2.18e-5, rel=1e-2)
    assert var[10] == pytest.approx(7.9e-5, rel=1e-2)
    assert var[500] == pytest.approx(3.1e-3, rel=2e-2)
    assert var[999] == pytest.approx(0.999, rel=1e-3)
    assert np.flatnonzero(d.posterior_variance >= 0.01).min() == 807
    assert (d.posterior_variance[807:] >= 0.01).all()


def test_linear_schedule():
    lin = GaussianDiffusion(1000, "linear")
    assert lin.betas[0] == pytest.approx(1e-4) and lin.betas[-1] == pytest.approx(0.02)
    with pytest.raises(ValueError, match="schedule"):
        GaussianDiffusion(1000, "quadratic")


def test_posterior_formulas(d):
    torch.manual_seed(0)
    x0, xt = torch.randn(3, 7, 263, dtype=torch.float64), torch.randn(3, 7, 263, dtype=torch.float64)
    t = torch.tensor([1, 300, 999])
    mean, var, logvar = d.q_posterior(x0, xt, t)
    for b, ti in enumerate(t.tolist()):
        ab, abp, beta = d.alphas_cumprod[ti], d.alphas_cumprod[ti - 1], d.betas[ti]
        c1 = beta * math.sqrt(abp) / (1 - ab)
        c2 = (1 - abp) * math.sqrt(1 - beta) / (1 - ab)
        assert torch.allclose(mean[b], c1 * x0[b] + c2 * xt[b])
        assert var[b, 0, 0].item() == pytest.approx(beta * (1 - abp) / (1 - ab))
        assert logvar[b, 0, 0].item() == pytest.approx(math.log(beta * (1 - abp) / (1 - ab)))
    # q_sample is the closed-form forward process
    noise = torch.randn_like(x0)
    xs = d.q_sample(x0, t, noise)
    ab = torch.tensor(d.alphas_cumprod[t.numpy()]).reshape(-1, 1, 1)
    assert torch.allclose(xs, ab.sqrt() * x0 + (1 - ab).sqrt() * noise)
    with pytest.raises(ValueError, match="t must be"):
        d.q_sample(x0, torch.tensor([0, 1, 1000]))


def test_respacing(d):
    same = d.respace(1000)
    assert same.timestep_map == list(range(1000))
    np.testing.assert_allclose(same.betas, d.betas, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(same.posterior_variance, d.posterior_variance, rtol=1e-9, atol=1e-15)
    r = d.respace(50)
    assert r.num_timesteps == 50 and r.timestep_map[0] == 0 and r.timestep_map[-1] == 999
    assert r.timestep_map == space_timesteps(1000, 50)
    # ᾱ is preserved on the kept indices (SpacedDiffusion)
    np.testing.assert_allclose(r.alphas_cumprod, d.alphas_cumprod[r.timestep_map], rtol=1e-8)
    with pytest.raises(ValueError, match="num_steps"):
        d.respace(0)
    with pytest.raises(ValueError, match="respace"):
        r.respace(10)


def _toy_denoiser(x, t):
    """A fixed smooth function of (x, t): enough to exercise the samplers."""
    return 0.5 * torch.tanh(x) + 1e-4 * t.reshape(-1, 1, 1).to(x)


def test_ddim_eta0_deterministic_and_seeded(d):
    r = d.respace(10)
    g = lambda s: torch.Generator().manual_seed(s)  # noqa: E731
    a = sample(_toy_denoiser, (2, 5, 8), r, sampler="ddim", eta=0.0, generator=g(1))
    noise = torch.randn(2, 5, 8, generator=g(1))
    b = sample(_toy_denoiser, (2, 5, 8), r, sampler="ddim", eta=0.0, noise=noise, generator=g(99))
    assert torch.equal(a, b)  # eta 0: only x_T is random
    p1 = sample(_toy_denoiser, (2, 5, 8), r, generator=g(3))
    p2 = sample(_toy_denoiser, (2, 5, 8), r, generator=g(3))
    p3 = sample(_toy_denoiser, (2, 5, 8), r, generator=g(4))
    assert torch.equal(p1, p2) and not torch.allclose(p1, p3)
    assert torch.isfinite(p1).all()


def test_guide_fn_and_callback(d):
    r = d.respace(6)
    seen = []

    def guide(mean, info):
        seen.append((info.step, info.t, info.t_original, info.variance))
        return mean * 0  # a guide that zeroes the mean shows it runs before the noise

    out = sample(_toy_denoiser, (1, 3, 4), r, guide_fn=guide, generator=torch.Generator().manual_seed(0))
    assert [s[1] for s in seen] == [5, 4, 3, 2, 1, 0]
    assert [s[2] for s in seen] == list(reversed(r.timestep_map))
    assert seen[0][3] == pytest.approx(r.variance(5))
    assert torch.count_nonzero(out) == 0  # final step adds no noise
    steps = []
    with pytest.raises(SamplingCancelled):
        sample(_toy_denoiser, (1, 3, 4), r, callback=lambda info: steps.append(info.step) or info.step < 2)
    assert steps == [0, 1, 2]


def test_cfg_wrapper_on_a_tiny_cmdm():
    from omni.model import CMDM, ModelConfig

    torch.manual_seed(0)
    model = CMDM(ModelConfig.tiny()).eval()
    calls = []
    model.register_forward_hook(lambda m, args, kwargs_out: calls.append(args[0].shape[0]))
    x, t = torch.randn(2, 16, 263), torch.tensor([500, 500])
    txt = torch.randn(2, 384)
    hint, mask = torch.randn(2, 16, 22, 3), torch.rand(2, 16, 22, 3) > 0.7
    with torch.no_grad():
        # the zero-initialised realism branch would hide the hint: give it weights
        for p in model.parameters():
            if not p.abs().sum():
                p.normal_(0, 0.05)
        one = ClassifierFreeDenoiser(model, txt, hint, mask, scale=1.0)(x, t)
        assert calls == [1, 1]   # one forward per sample: a sample never depends on its batch-mates
        assert torch.allclose(one, model(x, t, txt, hint, mask, uncond=False), atol=1e-5)
        calls.clear()
        out = ClassifierFreeDenoiser(model, txt, hint, mask, scale=2.5)(x, t)
        assert calls == [2, 2]  # per sample, cond and uncond in ONE forward of two
        cond = model(x, t, txt, hint, mask, uncond=False)
        unc = model(x, t, txt, hint, mask, uncond=True)
        assert torch.allclose(out, unc + 2.5 * (cond - unc), atol=1e-4)
        assert not torch.allclose(cond, unc, atol=1e-4)
        # the hint is present in the unconditional pass (CFG is over text only)
        assert not torch.allclose(unc, model(x, t, txt, hint, torch.zeros_like(mask), uncond=True), atol=1e-5)


def test_known_features_are_inpainted(d):
    """sample(known=(x0, where)): with known_until 0 the result equals x0 where known (no guide);
    released for the last steps, the network's own output decides there."""
    r = d.respace(8)
    shape = (2, 5, 4)
    known_x0 = torch.full(shape, 0.7)
    where = torch.zeros(shape, dtype=torch.bool)
    where[0, :, :2] = True                                   # sample 0, two features
    gen = [torch.Generator().manual_seed(i) for i in range(2)]
    out = sample(_toy_denoiser, shape, r, known=(known_x0, where), generator=gen)
    assert torch.equal(out[where], known_x0[where])
    free = sample(_toy_denoiser, shape, r, generator=[torch.Generator().manual_seed(i) for i in range(2)])
    assert not torch.allclose(free[where], known_x0[where])
    released = sample(_toy_denoiser, shape, r, known=(known_x0, where), known_until=3,
                      generator=[torch.Generator().manual_seed(i) for i in range(2)])
    assert not torch.equal(released[where], known_x0[where])
    with pytest.raises(ValueError, match="known"):
        sample(_toy_denoiser, shape, r, known=(known_x0, where.float()))
