"""Trainer (issue 3 item 8; spec §7, §4.3): loss, optimisation, checkpoints, resume, DDP."""
from __future__ import annotations

import os
import socket
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from omni.checkpoint import load_checkpoint, load_trainer_state
from omni.model import ModelConfig
from omni.train import TrainConfig, Trainer, masked_l2, train

torch.set_num_threads(1)


def _cfg(data: Path, out: Path, **kw) -> TrainConfig:
    base = dict(data=data, out=out, model="tiny", steps=4, batch_size=2, lr=1e-3, val_every=1000,
                save_every=1000, seed=3, progress=False)
    return TrainConfig(**{**base, **kw})


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return load_file(str(path / "model.safetensors"))


def test_masked_l2_matches_official_formula():
    pred = torch.zeros(2, 3, 4)
    target = torch.ones(2, 3, 4)
    target[1, 2] = 10.0  # a padded frame of sample 1: must not count
    mask = torch.tensor([[True, True, True], [True, True, False]])
    # sample 0: 12 / (4 * 3) = 1; sample 1: 8 / (4 * 2) = 1 -> mean 1
    assert float(masked_l2(pred, target, mask)) == pytest.approx(1.0)
    target[0, 0, 0] = 3.0  # sample 0: (11 + 9) / 12
    assert float(masked_l2(pred, target, mask)) == pytest.approx(((11 + 9) / 12 + 1) / 2)


def test_config_validation(tiny_data: Path, tmp_path: Path):
    for change, msg in [(dict(steps=0), "steps"), (dict(joint_sampling="all"), "joint_sampling"),
                        (dict(lr=0), "lr"), (dict(lr_schedule="step"), "lr_schedule"),
                        (dict(balance_kinds=2.0), "balance_kinds"), (dict(low_noise_share=-0.1), "low_noise_share"),
                        (dict(accel_weight=-1.0), "accel_weight"), (dict(data=tmp_path / "none"), "data folder")]:
        with pytest.raises(ValueError, match=msg):
            _cfg(change.pop("data", tiny_data), tmp_path / "o", **change)
    with pytest.raises(ValueError, match="preset"):
        Trainer(_cfg(tiny_data, tmp_path / "o", model="huge"))
    with pytest.raises(ValueError, match="--resume"):
        Trainer(_cfg(tiny_data, tmp_path / "never_trained", resume=True))


def test_one_step_lowers_loss_on_fixed_batch(tiny_data: Path, tmp_path: Path):
    trainer = Trainer(_cfg(tiny_data, tmp_path / "o", lr=1e-3))
    batch = trainer._to_device(next(trainer._epoch_batches(0, 0)))
    assert batch["features"].shape[0] == 2 and batch["hint_mask"].any()
    assert trainer.model_config == ModelConfig.tiny()

    def fixed_loss() -> float:
        trainer.model.eval()  # no dropout: the same function before and after the step
        with torch.no_grad():
            return float(trainer.loss(batch, torch.Generator().manual_seed(0)))

    before = fixed_loss()
    for group in trainer.optimizer.param_groups:
        group["lr"] = 1e-3
    trainer.model.eval()
    loss = trainer.loss(batch, torch.Generator().manual_seed(0))
    trainer.optimizer.zero_grad()
    loss.backward()
    trainer.optimizer.step()
    after = fixed_loss()
    assert after < before - 1e-3, (before, after)


def test_training_guidance_changes_the_input(tiny_data: Path, tmp_path: Path):
    plain = Trainer(_cfg(tiny_data, tmp_path / "a"))
    guided = Trainer(_cfg(tiny_data, tmp_path / "b", train_guidance=True))
    guided.model.load_state_dict(plain.model.state_dict())
    batch = plain._to_device(next(plain._epoch_batches(0, 0)))
    plain.model.eval(), guided.model.eval()
    with torch.no_grad():
        a = float(plain.loss(batch, torch.Generator().manual_seed(1)))
        b = float(guided.loss(batch, torch.Generator().manual_seed(1)))
    assert np.isfinite(b) and abs(a - b) > 1e-6


def test_resume_equals_uninterrupted_run(tiny_data: Path, tmp_path: Path):
    full = train(_cfg(tiny_data, tmp_path / "full", steps=4))
    assert full["step"] == 4 and not full["stopped_early"]
    train(_cfg(tiny_data, tmp_path / "pieces", steps=2))
    assert load_checkpoint(tmp_path / "pieces").training["step"] == 2
    resumed = train(_cfg(tiny_data, tmp_path / "pieces", steps=4, resume=True))
    assert resumed["step"] == 4
    a, b = _weights(tmp_path / "full"), _weights(tmp_path / "pieces")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    sa, sb = load_trainer_state(tmp_path / "full"), load_trainer_state(tmp_path / "pieces")
    assert sa["optimizer"]["state"][0]["step"] == sb["optimizer"]["state"][0]["step"] == 4
    assert torch.equal(sa["optimizer"]["state"][5]["exp_avg_sq"], sb["optimizer"]["state"][5]["exp_avg_sq"])
    # and training moved the weights away from a fresh initialisation with the same seed
    torch.manual_seed(3)
    from omni.model import CMDM
    fresh = CMDM(ModelConfig.tiny()).weights_state_dict()
    assert not torch.equal(fresh["embed_text.weight"], a["embed_text.weight"])


def test_cli_time_limit_validation_and_fine_tune(tiny_data: Path, tmp_path: Path):
    from omni.__main__ import main

    out = tmp_path / "cli"
    rc = main(["train", "--data", str(tiny_data), "--config", "tiny", "--out", str(out), "--steps", "50",
               "--batch-size", "2", "--time-limit", "0.0001", "--val-every", "1", "--seed", "1", "--no-progress",
               "--lr-schedule", "cosine", "--warmup-steps", "2", "--joint-sampling", "multi"])
    assert rc == 0
    ck = load_checkpoint(out)
    assert ck.training["step"] == 1  # stopped cleanly after the first step
    assert ck.training["history"][0]["val_loss"] > 0 and ck.text_encoder_name == "minilm"
    assert (out / "trainer_state.pt").is_file() and ck.meta["trained_steps"] == 1
    # fine-tune from that folder: its config and weights, fresh step counter
    ft = Trainer(_cfg(tiny_data, tmp_path / "ft", init_from=out, steps=1))
    assert ft.model_config == ck.config and ft.step == 0
    ref = ck.model.weights_state_dict()
    assert all(torch.equal(v, ref[k]) for k, v in ft.model.weights_state_dict().items())
    assert main(["train", "--data", str(tmp_path / "missing"), "--out", str(out)]) == 2


# ----------------------------------------------------------------------------- DDP (2 gloo ranks)

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ddp_worker(rank: int, world: int, port: int, data: str, out: str, result_dir: str) -> None:
    import torch.distributed as dist

    torch.set_num_threads(1)
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world),
                      LOCAL_RANK=str(rank))
    trainer = Trainer(_cfg(Path(data), Path(out), steps=2, batch_size=1, device="cpu"))
    assert trainer.dist.world_size == world and trainer.ddp is not None
    summary = trainer.fit()
    # every rank reports its own in-memory final parameters
    flat = torch.cat([p.detach().flatten() for p in trainer.model.parameters()])
    torch.save({"step": summary["step"], "flat": flat}, Path(result_dir) / f"rank{rank}.pt")
    dist.barrier()
    dist.destroy_process_group()


def test_ddp_two_gloo_ranks_stay_in_sync(tiny_data: Path, tmp_path: Path):
    import torch.multiprocessing as mp

    from omni.text import shared_text_encoder

    results = tmp_path / "results"
    results.mkdir()
    shared_text_encoder("minilm")  # loaded once here; the forked ranks inherit it (saves ~10 s each)
    mp.start_processes(_ddp_worker, args=(2, _free_port(), str(tiny_data), str(tmp_path / "ddp"), str(results)),
                       nprocs=2, join=True, start_method="fork")
    r0, r1 = (torch.load(results / f"rank{r}.pt", weights_only=True) for r in (0, 1))
    assert r0["step"] == r1["step"] == 2
    assert torch.equal(r0["flat"], r1["flat"])  # identical parameters on both ranks
    ck = load_checkpoint(tmp_path / "ddp")  # only rank 0 wrote, once
    assert ck.meta["world_size"] == 2 and ck.training["step"] == 2
    assert len(load_trainer_state(tmp_path / "ddp")["rng"]) == 2
    saved = torch.cat([v.flatten() for v in ck.model.parameters()])
    assert torch.equal(saved, r0["flat"])


def test_fine_tune_from_official_pt(tiny_data: Path, tmp_path: Path, monkeypatch):
    """The released .pt layout (pe buffers + clip_model.* keys) fine-tunes with the CLIP encoder."""
    from omni.model import CMDM
    from test_model import _tiny_clip

    tokenizer, clip = _tiny_clip()  # random weights, projection 512 like ViT-B/32
    clip.save_pretrained(tmp_path / "clip")
    tokenizer.save_pretrained(tmp_path / "clip")
    monkeypatch.setenv("OMNI_CLIP_PATH", str(tmp_path / "clip"))
    torch.manual_seed(0)
    official = CMDM(ModelConfig.official())
    sd = dict(official.state_dict(), **{"clip_model.ln_final.weight": torch.ones(512)})
    torch.save(sd, tmp_path / "model_humanml3d.pt")
    summary = train(_cfg(tiny_data, tmp_path / "ft", init_from=tmp_path / "model_humanml3d.pt", steps=1,
                         batch_size=1, lr=1e-5))
    assert summary["step"] == 1
    ck = load_checkpoint(tmp_path / "ft")
    assert ck.config == ModelConfig.official() and ck.text_encoder_name == "clip-vit-b32"
    moved = ck.model.weights_state_dict()["seqTransEncoder.layers.0.linear1.weight"]
    start = official.state_dict()["seqTransEncoder.layers.0.linear1.weight"]
    assert not torch.equal(moved, start) and (moved - start).abs().max() < 1e-4  # one small step


# ----------------------------------------------------------------------------- sample-efficiency levers (issue 8)

def test_ema_update_math():
    from omni.train import ema_decay_at, ema_update

    a, b = torch.nn.Linear(2, 1), torch.nn.Linear(2, 1)
    with torch.no_grad():
        a.weight.fill_(1.0), a.bias.fill_(0.0), b.weight.fill_(3.0), b.bias.fill_(1.0)
    ema_update(a, b, 0.9)  # 0.9 * 1 + 0.1 * 3 = 1.2; 0.9 * 0 + 0.1 * 1 = 0.1
    assert torch.allclose(a.weight, torch.full_like(a.weight, 1.2)) and torch.allclose(a.bias, torch.tensor([0.1]))
    assert ema_decay_at(0, 0.999) == pytest.approx(0.1) and ema_decay_at(10 ** 6, 0.999) == 0.999


def test_resume_with_ema_equals_uninterrupted_run(tiny_data: Path, tmp_path: Path):
    """EMA, text-only items, the velocity loss, word tokens and kind balancing on: 2 + 2 steps ==
    4 steps, for the shipped (EMA) weights and for the raw weights kept in trainer_state.pt."""
    kw = dict(ema_decay=0.9, hint_drop_prob=0.5, vel_weight=1.0, accel_weight=1.0, text_tokens=4, balance_kinds=0.5,
              low_noise_share=0.5)
    train(_cfg(tiny_data, tmp_path / "full", steps=4, **kw))
    train(_cfg(tiny_data, tmp_path / "pieces", steps=2, **kw))
    train(_cfg(tiny_data, tmp_path / "pieces", steps=4, resume=True, **kw))
    a, b = _weights(tmp_path / "full"), _weights(tmp_path / "pieces")
    assert all(torch.equal(a[k], b[k]) for k in a)
    ra, rb = (load_trainer_state(tmp_path / p)["model"] for p in ("full", "pieces"))
    assert all(torch.equal(ra[k], rb[k]) for k in ra)
    # the shipped weights are the average, not the last raw weights
    assert not torch.equal(a["embed_text.weight"], ra["embed_text.weight"])
    assert load_checkpoint(tmp_path / "full").config.text_tokens == 4
    with pytest.raises(ValueError, match="without EMA"):
        train(_cfg(tiny_data, tmp_path / "noema", steps=1))
        Trainer(_cfg(tiny_data, tmp_path / "noema", steps=2, resume=True, ema_decay=0.9))


def test_low_noise_share_moves_timesteps_to_the_lower_half(tiny_data: Path, tmp_path: Path):
    """low_noise_share p: a share p of the timesteps is drawn from [0, T/2), the rest from [0, T),
    so the lower half holds (1 + p) / 2 of them; p = 0 draws exactly the official stream."""
    shares = {}
    for p in (0.0, 0.5, 1.0):
        trainer = Trainer(_cfg(tiny_data, tmp_path / f"p{p}", steps=1, low_noise_share=p))
        t = trainer.sample_timesteps(20_000, torch.Generator().manual_seed(0))
        assert int(t.min()) >= 0 and int(t.max()) < trainer.diffusion.num_timesteps
        shares[p] = float((t < trainer.diffusion.num_timesteps // 2).float().mean())
    assert shares[0.0] == pytest.approx(0.5, abs=0.02) and shares[0.5] == pytest.approx(0.75, abs=0.02)
    assert shares[1.0] == 1.0
    uniform = trainer.sample_timesteps(20_000, torch.Generator().manual_seed(0), uniform=True)   # validation's
    assert float((uniform < trainer.diffusion.num_timesteps // 2).float().mean()) == pytest.approx(0.5, abs=0.02)
    official = torch.randint(0, 1000, (64,), generator=torch.Generator().manual_seed(3))
    assert torch.equal(Trainer(_cfg(tiny_data, tmp_path / "p0b", steps=1)).sample_timesteps(
        64, torch.Generator().manual_seed(3)), official)


def test_hint_dropout_gives_text_only_items(tiny_data: Path):
    from omni.data.loader import MotionDataset

    ds = MotionDataset(tiny_data, "all", joint_sampling="multi", seed=0, hint_drop_prob=0.5)
    empty = [not ds[i]["hint_mask"].any() for i in range(len(ds)) for _ in range(1)]
    ds.set_epoch(1)
    empty += [not ds[i]["hint_mask"].any() for i in range(len(ds))]
    assert 0.2 < np.mean(empty) < 0.8
    never = MotionDataset(tiny_data, "all", joint_sampling="multi", seed=0)
    assert all(never[i]["hint_mask"].any() for i in range(len(never)))
    with pytest.raises(ValueError, match="hint_drop_prob"):
        MotionDataset(tiny_data, "all", hint_drop_prob=1.5)


def test_velocity_loss_penalises_jitter():
    from omni.train import masked_velocity_l2

    target = torch.linspace(0, 1, 10).reshape(1, 10, 1).expand(1, 10, 3).contiguous()
    mask = torch.ones(1, 10, dtype=torch.bool)
    jitter = target + 0.1 * torch.tensor([(-1.0) ** i for i in range(10)]).reshape(1, 10, 1)
    shifted = target + 0.1  # same per-frame error, no jitter
    assert float(masked_velocity_l2(shifted, target, mask)) == pytest.approx(0.0, abs=1e-7)
    assert float(masked_velocity_l2(jitter, target, mask)) == pytest.approx(0.04, rel=1e-4)


def test_accel_loss_penalises_wobble_not_drift():
    """The second-difference loss: zero for an error that grows linearly (a drift), 0.4² for a
    ±0.1 frame-to-frame wobble; frames past the mask do not count."""
    from omni.train import masked_accel_l2

    target = torch.linspace(0, 1, 10).reshape(1, 10, 1).expand(1, 10, 3).contiguous()
    mask = torch.ones(1, 10, dtype=torch.bool)
    drift = target + 0.05 * torch.arange(10.0).reshape(1, 10, 1)
    jitter = target + 0.1 * torch.tensor([(-1.0) ** i for i in range(10)]).reshape(1, 10, 1)
    assert float(masked_accel_l2(drift, target, mask)) == pytest.approx(0.0, abs=1e-7)
    assert float(masked_accel_l2(jitter, target, mask)) == pytest.approx(0.16, rel=1e-4)
    tail = jitter.clone()
    tail[:, 5:] = target[:, 5:] + 100.0    # past the first 5 frames: masked out
    assert float(masked_accel_l2(tail, target, torch.arange(10)[None] < 5)) == pytest.approx(0.16, rel=1e-4)


def test_accel_max_t_gates_the_acceleration_loss_by_noise_level(tiny_data: Path, tmp_path: Path):
    """accel_max_t: items noised to t >= it add no acceleration term (the same batch, t and noise)."""
    def fixed_loss(**kw) -> tuple[float, torch.Tensor]:
        trainer = Trainer(_cfg(tiny_data, tmp_path / "o", **kw))
        trainer.model.eval()
        batch = trainer._to_device(next(trainer._epoch_batches(0, 0)))
        t = trainer.sample_timesteps(batch["features"].shape[0], torch.Generator().manual_seed(0))
        with torch.no_grad():
            return float(trainer.loss(batch, torch.Generator().manual_seed(0))), t

    plain, t = fixed_loss()
    cut = int(t.min())            # every item of the batch is noised to t >= cut
    assert cut > 0
    assert fixed_loss(accel_weight=1.0, accel_max_t=cut)[0] == pytest.approx(plain, rel=1e-6)
    assert fixed_loss(accel_weight=1.0, accel_max_t=1000)[0] > plain + 1e-6
    with pytest.raises(ValueError, match="accel_max_t"):
        _cfg(tiny_data, tmp_path / "o", accel_max_t=0)


def test_init_from_grows_word_tokens(tiny_data: Path, tmp_path: Path):
    base = tmp_path / "base"
    train(_cfg(tiny_data, base, steps=1))
    tr = Trainer(_cfg(tiny_data, tmp_path / "grown", init_from=base, text_tokens=4, steps=1))
    assert tr.model_config.text_tokens == 4
    assert set(tr.init_meta["init_fresh_keys"]) == {
        "embed_text_tokens.weight", "embed_text_tokens.bias", "text_token_pos",
        "c_embed_text_tokens.weight", "c_embed_text_tokens.bias", "c_text_token_pos"}
    ref = load_checkpoint(base).model.state_dict()
    own = tr.model.state_dict()
    assert all(torch.equal(own[k], v) for k, v in ref.items())
    assert tr.text.table.shape[1:] == (5, 384)


def test_init_from_grows_the_input_skip(tiny_data: Path, tmp_path: Path):
    """--input-skip on: the skip gate starts at zero (the grown model's output is the base's),
    learns at SKIP_GATE_LR_SCALE x the learning rate, and a training step moves it."""
    from omni.train import SKIP_GATE_LR_SCALE

    base = tmp_path / "base"
    train(_cfg(tiny_data, base, steps=1))
    tr = Trainer(_cfg(tiny_data, tmp_path / "skip", init_from=base, input_skip=True, steps=1))
    assert tr.model_config.input_skip and set(tr.init_meta["init_fresh_keys"]) == {"skip_gate.weight", "skip_gate.bias"}
    ref = load_checkpoint(base).model.eval()
    x, t = torch.randn(2, 40, 263), torch.tensor([3, 700])
    with torch.no_grad():
        assert torch.equal(ref(x, t, None, None, None), tr.model.eval()(x, t, None, None, None))
    assert [g.get("lr_scale") for g in tr.optimizer.param_groups] == [1.0, SKIP_GATE_LR_SCALE]
    tr.train_step(next(tr._batches()))
    assert tr.model.skip_gate.bias.abs().max() > 0
    train(_cfg(tiny_data, tmp_path / "skip", init_from=base, input_skip=True, steps=1))
    assert load_checkpoint(tmp_path / "skip").config.input_skip


def test_init_from_grows_the_skip_smoothing(tiny_data: Path, tmp_path: Path):
    """--skip-smoothing on, from a model with an input skip: the blur gates start at zero (the
    same output), learn in the skip gate's fast group, and a training step moves them; without
    an input skip the grown model is refused by its config."""
    base = tmp_path / "base"
    train(_cfg(tiny_data, base, input_skip=True, steps=2))
    tr = Trainer(_cfg(tiny_data, tmp_path / "smooth", init_from=base, skip_smoothing=True, steps=1))
    assert tr.model_config.skip_smoothing and set(tr.init_meta["init_fresh_keys"]) == {
        "skip_smooth.weight", "skip_smooth.bias"}
    ref = load_checkpoint(base).model.eval()
    x, t = torch.randn(2, 40, 263), torch.tensor([3, 700])
    with torch.no_grad():
        assert torch.equal(ref(x, t), tr.model.eval()(x, t))
    fast = [g for g in tr.optimizer.param_groups if g["lr_scale"] > 1][0]["params"]
    assert any(p is tr.model.skip_smooth.bias for p in fast)
    tr.train_step(next(tr._batches()))
    assert tr.model.skip_smooth.bias.abs().max() > 0
    with pytest.raises(ValueError, match="needs input_skip"):
        Trainer(_cfg(tiny_data, tmp_path / "bad", init_from=base, input_skip=False, skip_smoothing=True, steps=1))


def test_fit_skip_smoothing_only_moves_the_blur_gates_and_nothing_else(tiny_data: Path, tmp_path: Path):
    """--fit-skip-smoothing-only: a step changes the blur gates and leaves every other weight
    (the skip gate included) as it was; a model without blur gates is refused with the reason."""
    base = tmp_path / "base"
    train(_cfg(tiny_data, base, input_skip=True, steps=2))
    tr = Trainer(_cfg(tiny_data, tmp_path / "fit", init_from=base, skip_smoothing=True,
                      fit_skip_smoothing_only=True, steps=1))
    before = {k: v.clone() for k, v in tr.model.state_dict().items()}
    tr.train_step(next(tr._batches()))
    changed = {k for k, v in tr.model.state_dict().items() if not torch.equal(v, before[k])}
    assert changed and all(k.startswith("skip_smooth.") for k in changed)
    assert "skip_smooth.bias" in changed
    with pytest.raises(ValueError, match="fit_skip_smoothing_only.*has none"):
        Trainer(_cfg(tiny_data, tmp_path / "bad", init_from=base, fit_skip_smoothing_only=True, steps=1))


def test_freeze_skip_gates_trains_everything_but_the_input_skip(tiny_data: Path, tmp_path: Path):
    """--freeze-skip-gates: a joint step moves the network and leaves the skip gate and the fitted
    blur gates exactly as they were; a model without an input skip, or the flag together with
    --fit-skip-smoothing-only, is refused with the reason."""
    plain, base, fitted = tmp_path / "plain", tmp_path / "base", tmp_path / "fitted"
    train(_cfg(tiny_data, plain, steps=1))
    train(_cfg(tiny_data, base, input_skip=True, steps=2))
    train(_cfg(tiny_data, fitted, init_from=base, skip_smoothing=True, fit_skip_smoothing_only=True, steps=2))
    tr = Trainer(_cfg(tiny_data, tmp_path / "joint", init_from=fitted, freeze_skip_gates=True, steps=1))
    before = {k: v.clone() for k, v in tr.model.state_dict().items()}
    # fitted, so "unchanged" is not "still zero"
    assert before["skip_smooth.bias"].abs().max() > 0 and before["skip_gate.bias"].abs().max() > 0
    tr.train_step(next(tr._batches()))
    changed = {k for k, v in tr.model.state_dict().items() if not torch.equal(v, before[k])}
    assert not any(k.startswith(("skip_smooth.", "skip_gate.")) for k in changed)
    assert "output_process.poseFinal.weight" in changed
    with pytest.raises(ValueError, match="freeze_skip_gates.*has none"):
        Trainer(_cfg(tiny_data, tmp_path / "bad", init_from=plain, freeze_skip_gates=True, steps=1))
    with pytest.raises(ValueError, match="contradict"):
        _cfg(tiny_data, tmp_path / "bad2", init_from=fitted, freeze_skip_gates=True,
             fit_skip_smoothing_only=True, steps=1)


def test_foot_contact_loss_measures_planted_feet_sliding(reference_dir: Path):
    """MDM's foot-contact loss: a real walk pays only its own small contact motion; the same walk
    with the whole body drifting sideways (planted feet sliding) pays more; frames outside the
    frame mask and feet in the air pay nothing."""
    from omni.motion.representation import joints_to_features
    from omni.pipeline import default_norms
    from omni.train import foot_contact_l2

    norm, _ = default_norms()
    walk = np.load(reference_dir / "humanml3d" / "new_joints_012314.npy").astype(np.float64)[:81]
    x0 = torch.as_tensor(norm.normalize(joints_to_features(walk)), dtype=torch.float32)[None]   # [1, 80, 263]
    frames = torch.ones(1, 80, dtype=torch.bool)
    own = float(foot_contact_l2(x0, x0, frames, norm))
    slid = walk.copy()
    slid[..., 0] += 0.03 * np.arange(81)[:, None]                                # 3 cm a frame sideways
    pred = torch.as_tensor(norm.normalize(joints_to_features(slid)), dtype=torch.float32)[None]
    assert float(foot_contact_l2(pred, x0, frames, norm)) > own + 0.0005
    assert float(foot_contact_l2(pred, x0, torch.zeros_like(frames), norm)) == 0.0
    with pytest.raises(ValueError, match="foot_weight"):
        TrainConfig(data="x", out="y", foot_weight=-1.0)
