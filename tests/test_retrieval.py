"""Retrieval-augmented sampling (issue 8 item 2): the bank, its checks, init='retrieval'."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from omni.retrieval import RetrievalBank

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def pipe_and_bank(tiny_data: Path, tmp_path_factory):
    from omni.motion.normalization import FeatureNorm
    from omni.pipeline import OmniControlPipeline

    pipe = OmniControlPipeline.random_init(seed=0)
    bank = RetrievalBank.build(tiny_data, pipe.text_encoder, pipe.feature_norm, split="all")
    folder = tmp_path_factory.mktemp("bank")
    bank.save(folder)
    return pipe, RetrievalBank.load(folder, "minilm", pipe.feature_norm), folder, FeatureNorm.from_dir(tiny_data)


def test_bank_returns_the_clip_of_its_own_caption(pipe_and_bank, tiny_data: Path):
    pipe, bank, _, _ = pipe_and_bank
    assert len(bank) >= 6 and len(bank.captions) > len(bank)
    for i in (0, len(bank.captions) // 2, len(bank.captions) - 1):
        best = bank.query(pipe.text_encoder.encode([bank.captions[i]])[0], k=3)[0]
        assert best.score == pytest.approx(1.0, abs=1e-3)
        assert bank.captions[i] in [c for c, k, m in zip(bank.captions, bank.caption_clip, bank.caption_mirror)
                                    if k == best.clip and m == best.mirror]
    # clips come back as the real joints (float16 offsets from the pelvis: sub-millimetre)
    real = np.load(tiny_data / "new_joints" / f"{bank.clip_ids[0]}.npy")
    assert np.abs(bank.joints(0) - real).max() < 1e-3
    mirrored = bank.joints(0, mirror=True)
    assert np.allclose(mirrored[:, 0, 0], -real[:, 0, 0], atol=1e-3)


def test_bank_refuses_another_model(pipe_and_bank):
    _, _, folder, other_norm = pipe_and_bank
    with pytest.raises(ValueError, match="another model"):
        RetrievalBank.load(folder, "minilm", other_norm)
    with pytest.raises(ValueError, match="text encoder"):
        RetrievalBank.load(folder, "clip-vit-b32")
    with pytest.raises(ValueError, match="not found"):
        RetrievalBank.load(folder / "nowhere")
    (folder / "broken").mkdir()
    for name in ("retrieval_bank.json", "retrieval_bank.safetensors"):
        (folder / "broken" / name).write_text("{not json")
    with pytest.raises(ValueError, match="JSON"):
        RetrievalBank.load(folder / "broken")


def test_retrieval_init_starts_from_a_noised_real_clip(pipe_and_bank):
    pipe, bank, _, _ = pipe_and_bank
    with pytest.raises(ValueError, match="retrieval bank"):
        pipe.generate("a person bows", init="retrieval", preset="fast")
    assert pipe.generate("a person bows", preset="fast", length=40).settings["init"] == "noise"  # auto, no bank
    pipe.retrieval_bank = bank
    try:
        steps = []
        res = pipe.generate(bank.captions[0], preset="fast", length=40, seed=1, init_strength=0.5,
                            progress=lambda s, n, p: steps.append(n))
        assert res.settings["init"] == "retrieval" and steps[0] == 10  # half of the 20 steps
        used = res.settings["retrieved"][0]
        assert used["score"] == pytest.approx(1.0, abs=1e-3) and used["clip"] in bank.clip_ids
        with pytest.raises(ValueError, match="init_strength"):
            pipe.generate("x", preset="fast", init="retrieval", init_strength=0.0)
        with pytest.raises(ValueError, match="init"):
            pipe.generate("x", preset="fast", init="bank")
        # the paper preset never retrieves
        assert pipe.check_inputs("x", None, 40, 0, 1, "paper", 2, None, {})[2]["init"] == "noise"
    finally:
        pipe.retrieval_bank = None
