"""CMDM network, text encoders and checkpoints (issue 3 items 1-2; spec §2)."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from omni.checkpoint import (DEFAULT_CHECKPOINT_DIR, convert_official, load_checkpoint, load_official_state_dict,
                             load_trainer_state, save_checkpoint)
from omni.model import CMDM, PE_BUFFER_KEYS, SKIP_SMOOTHING_SIGMAS, ModelConfig, gaussian_blurs
from omni.motion.normalization import FeatureNorm, HintNorm
from omni.text import ClipTextEncoder, MiniLMEncoder, clip_token_ids, get_text_encoder, shared_text_encoder

torch.set_num_threads(1)
B, T = 2, 40


def _inputs(cfg: ModelConfig, b: int = B, n: int = T, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(b, n, cfg.num_features, generator=g)
    t = torch.randint(0, 1000, (b,), generator=g)
    text = torch.randn(b, cfg.text_dim, generator=g)
    hint = torch.randn(b, n, 22, 3, generator=g)
    mask = torch.zeros(b, n, 22, 3, dtype=torch.bool)
    mask[:, ::7, 0] = True      # pelvis every 7th frame
    mask[0, 5:9, 21, 1] = True  # right wrist, y only
    return x, t, text, hint * mask, mask


def _mdm_only(model: CMDM, x, t, text) -> torch.Tensor:
    """The main branch alone (plain MDM), written out independently of CMDM.forward."""
    emb = model.embed_timestep.time_embed(model.sequence_pos_encoder.pe[t, 0]) + model.embed_text(text)
    s = torch.cat([emb[:, None], model.input_process.poseEmbedding(x)], 1)
    s = s + model.sequence_pos_encoder.pe[: s.shape[1], 0]
    for layer in model.seqTransEncoder.layers:
        s = layer(s)
    return model.output_process.poseFinal(s[:, 1:])


def _randomise_zero_layers(model: CMDM) -> None:
    with torch.no_grad():
        for conv in model.zero_convs:
            conv.weight.normal_(0, 0.05)
            conv.bias.normal_(0, 0.05)
        last = model.input_hint_block.poseEmbedding[3]
        last.weight.normal_(0, 0.05)
        last.bias.normal_(0, 0.05)


# ----------------------------------------------------------------------------- config / model

def test_config_presets_and_round_trip():
    assert ModelConfig.official() == ModelConfig()
    small = ModelConfig.small()
    assert (small.latent_dim, small.num_layers, small.num_heads, small.ff_size, small.text_dim) == (256, 4, 4, 512, 384)
    assert ModelConfig.from_dict(json.loads(json.dumps(small.to_dict()))) == small
    assert ModelConfig.preset("tiny") == ModelConfig.tiny()
    with pytest.raises(ValueError, match="num_heads"):
        ModelConfig(latent_dim=30, num_heads=4)
    with pytest.raises(ValueError, match="unknown fields"):
        ModelConfig.from_dict({"latent_dim": 64, "bogus": 1})
    with pytest.raises(ValueError, match="preset"):
        ModelConfig.preset("huge")
    assert 5_000_000 < CMDM(small).num_parameters() < 5_500_000


def test_official_state_dict_matches_spec(shared_dir: Path):
    spec = json.loads((shared_dir / "spec" / "omnicontrol_state_dict.json").read_text())
    with torch.device("meta"):
        model = CMDM(ModelConfig.official())
    ours = [(k, list(v.shape)) for k, v in model.state_dict().items()]
    ref = [(e["name"], e["shape"]) for e in spec["state_dict"]]
    assert len(ours) == spec["num_keys_excluding_clip"] == 238
    assert ours == ref  # same names, shapes and order
    assert model.num_parameters() == spec["num_trainable_params_excluding_clip"] == 38_549_255
    assert set(PE_BUFFER_KEYS) == set(spec["buffer_keys"])
    for key in spec["zero_initialized_keys"]:
        assert key in dict(ours)


def test_forward_shapes_and_dtype():
    cfg = ModelConfig.tiny()
    model = CMDM(cfg).eval()
    x, t, text, hint, mask = _inputs(cfg)
    out = model(x, t, text, hint, mask)
    assert out.shape == (B, T, 263) and out.dtype == torch.float32 and torch.isfinite(out).all()
    assert model(x[:, :1], t, None).shape == (B, 1, 263)   # no text, no hint
    assert model(x, t[0], text, hint, mask).shape == (B, T, 263)  # scalar t broadcasts


def test_zero_init_realism_branch_changes_nothing():
    cfg = ModelConfig.tiny(dropout=0.0)
    torch.manual_seed(0)
    model = CMDM(cfg).eval()
    x, t, text, hint, mask = _inputs(cfg)
    with torch.no_grad():
        with_hint = model(x, t, text, hint, mask)
        no_hint = model(x, t, text)
        zero_hint = model(x, t, text, torch.zeros_like(hint), torch.zeros_like(mask))
        mdm = _mdm_only(model, x, t, text)
    torch.testing.assert_close(with_hint, mdm, rtol=1e-5, atol=1e-5)
    assert torch.equal(with_hint, no_hint) and torch.equal(with_hint, zero_hint)
    # ... also with the trainable copy initialised from the base (the paper's variant)
    model.init_control_from_base()
    for a, b in zip(model.seqTransEncoder.parameters(), model.c_seqTransEncoder.parameters()):
        assert torch.equal(a, b)
    with torch.no_grad():
        torch.testing.assert_close(model(x, t, text, hint, mask), mdm, rtol=1e-5, atol=1e-5)
    flagged = CMDM(replace(cfg, init_control_from_base=True))
    assert torch.equal(flagged.c_embed_text.weight, flagged.embed_text.weight)
    assert torch.equal(flagged.c_input_process.poseEmbedding.weight, flagged.input_process.poseEmbedding.weight)
    assert not torch.equal(model.c_embed_text.weight, CMDM(cfg).c_embed_text.weight)
    # once the zero layers are trained the hint matters (so the equalities above can fail)
    _randomise_zero_layers(model)
    with torch.no_grad():
        assert (model(x, t, text, hint, mask) - mdm).abs().max() > 1e-3


def test_hint_mask_semantics():
    cfg = ModelConfig.tiny(dropout=0.0)
    model = CMDM(cfg).eval()
    _randomise_zero_layers(model)
    x, t, text, hint, mask = _inputs(cfg)
    with torch.no_grad():
        ref = model(x, t, text, hint, mask)
        # values outside the mask are ignored (the model multiplies by the mask) ...
        assert torch.equal(ref, model(x, t, text, hint + 5.0 * ~mask, mask))
        # ... and a controlled value of exactly 0 still counts as controlled (explicit mask,
        # unlike the official non-zero test)
        zero_target = torch.zeros_like(hint)
        assert not torch.allclose(model(x, t, text, zero_target, mask), model(x, t, text))


def test_uncond_and_text_dropout():
    cfg = ModelConfig.tiny(dropout=0.0)
    model = CMDM(cfg).eval()
    x, t, text, hint, mask = _inputs(cfg)
    with torch.no_grad():
        uncond = model(x, t, text, hint, mask, uncond=True)
        assert torch.equal(uncond, model(x, t, torch.zeros_like(text), hint, mask))
        assert torch.equal(uncond, model(x, t, None, hint, mask))
        per_sample = model(x, t, text, hint, mask, uncond=torch.tensor([True, False]))
        cond = model(x, t, text, hint, mask)
    assert torch.equal(per_sample[0], uncond[0]) and torch.allclose(per_sample[1], cond[1], atol=1e-6)
    assert not torch.allclose(cond, uncond)
    # training mode, p = 1: the text is always dropped; p = 0: never
    always = CMDM(replace(cfg, cond_mask_prob=1.0))
    always.load_state_dict(model.state_dict())
    never = CMDM(replace(cfg, cond_mask_prob=0.0))
    never.load_state_dict(model.state_dict())
    with torch.no_grad():
        assert torch.equal(always.train()(x, t, text, hint, mask), uncond)
        assert torch.allclose(never.train()(x, t, text, hint, mask), cond, atol=1e-6)
    # p = 0.5 per branch and sample: across draws both kept and dropped rows occur
    half = CMDM(replace(cfg, cond_mask_prob=0.5))
    half.load_state_dict(model.state_dict())
    half.train()
    torch.manual_seed(1)
    keeps = torch.stack([half._keep_text(torch.zeros(B, dtype=torch.bool))
                         for _ in range(200)]).float().mean()
    assert 0.4 < float(keeps) < 0.6


def test_padding_mask_option():
    cfg = ModelConfig.tiny(dropout=0.0)
    x, t, text, hint, mask = _inputs(cfg)
    frame_mask = torch.ones(B, T, dtype=torch.bool)
    frame_mask[:, 30:] = False
    x2 = x.clone()
    x2[:, 30:] += 3.0  # change only padded frames
    official = CMDM(cfg).eval()
    padded = CMDM(replace(cfg, use_padding_mask=True)).eval()
    padded.load_state_dict(official.state_dict())
    with torch.no_grad():
        a, b = padded(x, t, text, hint, mask, frame_mask), padded(x2, t, text, hint, mask, frame_mask)
        torch.testing.assert_close(a[:, :30], b[:, :30], rtol=1e-5, atol=1e-5)
        # the official model has no key-padding mask: padded frames leak into valid ones
        c, d = official(x, t, text, hint, mask, frame_mask), official(x2, t, text, hint, mask, frame_mask)
        assert (c[:, :30] - d[:, :30]).abs().max() > 1e-4
        torch.testing.assert_close(official(x, t, text, hint, mask), padded(x, t, text, hint, mask))


def test_forward_validation():
    cfg = ModelConfig.tiny()
    model = CMDM(cfg)
    x, t, text, hint, mask = _inputs(cfg)
    cases = [
        (dict(x_t=x[..., :100]), "x_t"), (dict(t=t[:1]), "t must"), (dict(t=t.float()), "integer"),
        (dict(text_emb=text[:, :10]), "text_emb"), (dict(hint=hint[:, :, :5]), "hint must"),
        (dict(hint_mask=None), "hint_mask is required"), (dict(hint_mask=mask.float()), "hint_mask must"),
        (dict(frame_mask=torch.ones(B, T + 1, dtype=torch.bool)), "frame_mask"),
        (dict(x_t=torch.zeros(B, 197, 263)), "frames"),
    ]
    for change, msg in cases:
        kwargs = dict(x_t=x, t=t, text_emb=text, hint=hint, hint_mask=mask)
        kwargs.update(change)
        if "x_t" in change and change["x_t"].shape[1] != T:
            kwargs.update(hint=None, hint_mask=None)
        with pytest.raises(ValueError, match=msg):
            model(**kwargs)


# ----------------------------------------------------------------------------- checkpoints

@pytest.fixture(scope="module")
def norms(reference_dir: Path):
    return (FeatureNorm.from_dir(reference_dir / "humanml3d"), HintNorm.from_dir(reference_dir / "omnicontrol"))


def test_save_load_round_trip_bitwise(tmp_path: Path, norms):
    cfg = ModelConfig.tiny()
    torch.manual_seed(3)
    model = CMDM(cfg)
    _randomise_zero_layers(model)
    model.eval()
    out_dir = tmp_path / "ckpt"
    save_checkpoint(out_dir, model, cfg, *norms, meta={"note": "test"}, training={"step": 7},
                    trainer_state={"step": torch.tensor(7), "list": [1, 2.5]})
    assert sorted(p.name for p in out_dir.iterdir()) == sorted(
        ["config.json", "model.safetensors", "Mean.npy", "Std.npy", "Mean_raw.npy", "Std_raw.npy",
         "training.json", "trainer_state.pt"])
    assert not (tmp_path / "ckpt.tmp").exists()
    ck = load_checkpoint(out_dir)
    assert ck.config == cfg and ck.text_encoder_name == "minilm" and ck.meta == {"note": "test"}
    assert ck.training == {"step": 7} and not ck.model.training
    np.testing.assert_array_equal(ck.feature_norm.std, norms[0].std)
    np.testing.assert_array_equal(ck.hint_norm.mean, norms[1].mean)
    x, t, text, hint, mask = _inputs(cfg)
    with torch.no_grad():
        assert torch.equal(model(x, t, text, hint, mask), ck.model(x, t, text, hint, mask))
    assert load_trainer_state(out_dir)["list"] == [1, 2.5]
    # overwrite in place (atomic swap), then bad folders
    save_checkpoint(out_dir, ck.model, cfg, *norms, meta={"note": "second"})
    assert load_checkpoint(out_dir).meta == {"note": "second"} and load_trainer_state(out_dir) is None
    with pytest.raises(ValueError, match="does not exist"):
        load_checkpoint(tmp_path / "missing")
    (out_dir / "Std_raw.npy").unlink()
    with pytest.raises(ValueError, match="Std_raw.npy"):
        load_checkpoint(out_dir)
    with pytest.raises(ValueError, match="model_config"):
        save_checkpoint(tmp_path / "x", model, ModelConfig.small(), *norms)
    assert DEFAULT_CHECKPOINT_DIR.parts[-2:] == ("weights", "default")


def test_save_refuses_a_linked_folder_and_leaves_it_alone(tmp_path: Path, norms):
    """A symbolic link as the checkpoint folder: save refuses before writing anything, naming the
    link (the swap-in by renaming would replace the link, and the link's target kept its old
    files), and the training config refuses it at once, not at the first save."""
    from omni.train import TrainConfig
    cfg = ModelConfig.tiny()
    target, link = tmp_path / "real", tmp_path / "link"
    target.mkdir()
    (target / "keep.txt").write_text("x")
    link.symlink_to(target, target_is_directory=True)
    with pytest.raises(ValueError, match=r"link.*symbolic link"):
        save_checkpoint(link, CMDM(cfg), cfg, *norms)
    assert link.is_symlink() and sorted(p.name for p in target.iterdir()) == ["keep.txt"]
    assert not (tmp_path / "link.tmp").exists()
    data = tmp_path / "data"
    data.mkdir()
    with pytest.raises(ValueError, match="symbolic link"):
        TrainConfig(data=data, out=link)


def test_official_pt_round_trip_and_convert(tmp_path: Path, norms, reference_dir: Path):
    cfg = ModelConfig.official()
    torch.manual_seed(4)
    model = CMDM(cfg)
    _randomise_zero_layers(model)
    model.eval()
    sd = dict(model.state_dict())  # the official layout: includes the 4 pe buffers
    sd["clip_model.positional_embedding"] = torch.zeros(77, 512)
    sd["clip_model.token_embedding.weight"] = torch.zeros(10, 512)
    pt = tmp_path / "model_humanml3d.pt"
    torch.save(sd, pt)
    state = load_official_state_dict(pt)
    assert len(state) == 234 and not any(k.startswith("clip_model.") for k in state)
    loaded = CMDM(cfg).eval()
    loaded.load_weights(state)
    x, t, text, hint, mask = _inputs(cfg, b=1, n=24)
    with torch.no_grad():
        expected = model(x, t, text, hint, mask)
        assert torch.equal(loaded(x, t, text, hint, mask), expected)
    # converter -> our folder (CLIP text encoder, HumanML3D stats)
    stats = tmp_path / "stats"
    stats.mkdir()
    for src in ("humanml3d/Mean.npy", "humanml3d/Std.npy", "omnicontrol/Mean_raw.npy", "omnicontrol/Std_raw.npy"):
        (stats / Path(src).name).write_bytes((reference_dir / src).read_bytes())
    ck = load_checkpoint(convert_official(pt, tmp_path / "converted", stats))
    assert ck.text_encoder_name == "clip-vit-b32" and ck.config == cfg
    with torch.no_grad():
        assert torch.equal(ck.model(x, t, text, hint, mask), expected)
    # strict: a missing or mis-shaped key is named
    bad = {k: v for k, v in sd.items() if k != "zero_convs.3.bias"}
    torch.save(bad, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="zero_convs.3.bias"):
        load_official_state_dict(tmp_path / "bad.pt")
    bad = dict(sd, **{"embed_text.weight": torch.zeros(512, 384)})
    torch.save(bad, tmp_path / "bad2.pt")
    with pytest.raises(ValueError, match="embed_text.weight"):
        load_official_state_dict(tmp_path / "bad2.pt")
    with pytest.raises(ValueError, match="not found"):
        load_official_state_dict(tmp_path / "nope.pt")


# ----------------------------------------------------------------------------- text encoders

def test_minilm_encoder():
    enc = shared_text_encoder("minilm")
    assert isinstance(enc, MiniLMEncoder) and enc.dim == 384 and enc.name == "minilm"
    texts = ["a person walks forward", "", "a person jumps up", "a person walks forward", "   "]
    before = enc.num_encoded
    out = enc.encode(texts)
    assert out.shape == (5, 384) and out.dtype == torch.float32
    assert torch.equal(out[1], torch.zeros(384)) and torch.equal(out[4], torch.zeros(384))
    torch.testing.assert_close(out[[0, 2]].norm(dim=1), torch.ones(2))
    assert torch.equal(out[0], out[3]) and not torch.allclose(out[0], out[2])
    assert enc.num_encoded - before <= 2  # two distinct non-empty strings
    count = enc.num_encoded
    again = enc.encode(["a person jumps up"])
    assert enc.num_encoded == count and torch.equal(again[0], out[2])  # cached
    sim_close = float(enc.encode(["a man walks forward"])[0] @ out[0])
    assert sim_close > float(out[2] @ out[0])  # paraphrase closer than a different action
    with pytest.raises(ValueError, match="list of strings"):
        enc.encode("a person walks")
    with pytest.raises(ValueError, match=r"texts\[1\]"):
        enc.encode(["ok", 3])
    with pytest.raises(ValueError, match="unknown text encoder"):
        get_text_encoder("bert")


def _tiny_clip():
    from tokenizers import pre_tokenizers
    from transformers import CLIPTextConfig, CLIPTextModelWithProjection, CLIPTokenizer

    vocab = {"<|startoftext|>": 0, "<|endoftext|>": 1}
    alphabet = sorted(pre_tokenizers.ByteLevel.alphabet())
    for suffix in ("", "</w>"):
        for ch in alphabet:
            vocab[ch + suffix] = len(vocab)
    tokenizer = CLIPTokenizer(vocab=vocab, merges=[])
    config = CLIPTextConfig(vocab_size=len(vocab), hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                            num_attention_heads=2, max_position_embeddings=77, projection_dim=512,
                            bos_token_id=0, eos_token_id=1, pad_token_id=1)
    torch.manual_seed(0)
    return tokenizer, CLIPTextModelWithProjection(config)


def test_clip_tokens_follow_official_context():
    tokenizer, _ = _tiny_clip()
    short = clip_token_ids(tokenizer, ["ab c"])
    body = tokenizer(["ab c"], add_special_tokens=False)["input_ids"][0]
    assert short.shape == (1, 77)
    assert short[0, : len(body) + 2].tolist() == [0, *body, 1] and short[0, len(body) + 2:].eq(0).all()
    long = clip_token_ids(tokenizer, ["x" * 40])  # 40 character tokens -> truncated
    row = long[0].tolist()
    assert row[0] == 0 and row[21] == 1 and len(set(row[1:21])) == 1 and all(v == 0 for v in row[22:])


def test_clip_encoder_tiny_random(tmp_path: Path, monkeypatch):
    tokenizer, model = _tiny_clip()
    enc = ClipTextEncoder.from_components(tokenizer, model)
    out = enc.encode(["a person walks", "", "a " * 30])  # "a </w>" is one token: 30 tokens
    assert out.shape == (3, 512) and out.dtype == torch.float32 and torch.equal(out[1], torch.zeros(512))
    # truncation keeps the first 20 tokens and ends with EOT: same as the 20-token prompt,
    # different from a 19-token one (so the comparison can fail)
    torch.testing.assert_close(enc.encode(["a " * 20])[0], out[2], rtol=1e-5, atol=1e-5)
    assert not torch.allclose(enc.encode(["a " * 19])[0], out[2], atol=1e-4)
    # loading from a local folder (and the env var), and the error when weights are absent
    model.save_pretrained(tmp_path / "clip")
    tokenizer.save_pretrained(tmp_path / "clip")
    monkeypatch.setenv("OMNI_CLIP_PATH", str(tmp_path / "clip"))
    from_path = get_text_encoder("clip-vit-b32")
    torch.testing.assert_close(from_path.encode(["a person walks"]), out[:1], rtol=1e-5, atol=1e-5)
    monkeypatch.delenv("OMNI_CLIP_PATH")
    with pytest.raises(ValueError, match="OMNI_CLIP_PATH"):
        ClipTextEncoder()


def test_word_tokens_keep_words_apart_and_drop_with_the_text():
    """text_tokens > 0: text_emb [B, 1 + N, D]; the token rows change the output, an
    unconditional pass ignores them entirely, and padding rows (all zero) are not attended."""
    cfg = ModelConfig.tiny(dropout=0.0, text_tokens=4)
    torch.manual_seed(0)
    model = CMDM(cfg).eval()
    x, t, _, hint, mask = _inputs(ModelConfig.tiny())
    text = torch.randn(B, 5, 384)
    text[:, 3:] = 0.0  # two padding rows
    with torch.no_grad():
        out = model(x, t, text, hint, mask)
        other = text.clone()
        other[:, 1] = torch.randn(B, 384)  # another word, same pooled vector
        assert not torch.allclose(model(x, t, other, hint, mask), out, atol=1e-5)
        uncond = model(x, t, text, hint, mask, uncond=True)
        assert torch.allclose(model(x, t, other, hint, mask, uncond=True), uncond, atol=1e-6)
        assert torch.allclose(model(x, t, None, hint, mask), uncond, atol=1e-6)
        padded = text.clone()
        padded[:, 4] = 0.0  # already zero: same output; a non-zero padding row would change it
        assert torch.allclose(model(x, t, padded, hint, mask), out, atol=1e-6)
    with pytest.raises(ValueError, match="text_emb"):
        model(x, t, torch.randn(B, 384), hint, mask)
    with pytest.raises(ValueError, match="text_tokens"):
        ModelConfig.tiny(text_tokens=-1)
    # the official layout has no token parameters
    assert not any("text_token" in k for k in CMDM(ModelConfig.tiny()).state_dict())


def test_input_skip_starts_as_the_plain_network_and_is_validated():
    """ModelConfig.input_skip: x0 = network + g(t) * x_t with a zero-initialised gate, so the
    same weights give the same output until the gate learns; the official layout has no gate."""
    torch.manual_seed(0)
    plain = CMDM(ModelConfig.tiny()).eval()
    skip = CMDM(replace(ModelConfig.tiny(), input_skip=True)).eval()
    missing, unexpected = skip.load_state_dict(plain.state_dict(), strict=False)
    assert set(missing) == {"skip_gate.weight", "skip_gate.bias"} and not unexpected
    x, t = torch.randn(2, 30, 263), torch.tensor([5, 900])
    with torch.no_grad():
        assert torch.equal(plain(x, t, None, None, None), skip(x, t, None, None, None))
        skip.skip_gate.bias.fill_(1.0)
        assert torch.allclose(skip(x, t, None, None, None), plain(x, t, None, None, None) + x, atol=1e-5)
    assert "skip_gate.weight" not in CMDM(ModelConfig.official()).state_dict()
    with pytest.raises(ValueError, match="input_skip"):
        ModelConfig(input_skip="yes")


def test_skip_smoothing_starts_as_the_plain_skip_and_blurs_only_real_frames():
    """ModelConfig.skip_smoothing: the zero-initialised blur gates leave the skip model's output
    unchanged; a gate of 1 on a blur makes the skip carry that blur of x_t, computed over the
    frames that exist (padding changes nothing on real frames, a constant stays constant)."""
    torch.manual_seed(0)
    cfg = replace(ModelConfig.tiny(), input_skip=True, use_padding_mask=True)
    skip = CMDM(cfg).eval()
    smooth = CMDM(replace(cfg, skip_smoothing=True)).eval()
    missing, unexpected = smooth.load_state_dict(skip.state_dict(), strict=False)
    assert set(missing) == {"skip_smooth.weight", "skip_smooth.bias"} and not unexpected
    x, t = torch.randn(2, 40, 263), torch.tensor([5, 900])
    with torch.no_grad():
        skip.skip_gate.bias.fill_(1.0)
        smooth.skip_gate.bias.fill_(1.0)
        assert torch.equal(skip(x, t), smooth(x, t))
        last = len(SKIP_SMOOTHING_SIGMAS) - 1
        smooth.skip_smooth.bias.view(len(SKIP_SMOOTHING_SIGMAS), -1)[last].fill_(1.0)
        valid = torch.ones(2, 40, dtype=torch.bool)
        blurred = gaussian_blurs(x, valid, SKIP_SMOOTHING_SIGMAS)[last]
        assert torch.allclose(smooth(x, t) - skip(x, t), blurred - x, atol=1e-5)
        # white noise loses most of its power in the widest blur; its second difference far more
        assert blurred.var() < 0.15 * x.var()
        assert blurred.diff(2, dim=1).var() < 0.01 * x.diff(2, dim=1).var()
        # padded frames: the real frames' output equals that of the trimmed batch
        frames = torch.arange(40)[None] < torch.tensor([[40], [25]])
        padded = smooth(x, t, frame_mask=frames)
        assert torch.allclose(padded[1, :25], smooth(x[1:, :25], t[1:])[0], atol=1e-5)
        flat = torch.full((1, 30, 263), 0.7)
        assert all(torch.allclose(b, flat) for b in gaussian_blurs(flat, torch.ones(1, 30, dtype=torch.bool),
                                                                    SKIP_SMOOTHING_SIGMAS))
    with pytest.raises(ValueError, match="needs input_skip"):
        ModelConfig(skip_smoothing=True)
    with pytest.raises(ValueError, match="skip_smoothing"):
        ModelConfig(input_skip=True, skip_smoothing=1)
