"""Retrieval-augmented sampling (issue 8 item 2): the bank, its checks, init='retrieval'."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from omni.pipeline import PRESETS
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
        assert best.caption == bank.captions[i] and best.score >= 1.0 - 1e-3   # similarity 1 + its kind's share
        assert bank.captions[i] in [c for c, k, m in zip(bank.captions, bank.caption_clip, bank.caption_mirror)
                                    if k == best.clip and m == best.mirror]
    # every pair within the margin competes on length: long enough first, then by relevance
    q = pipe.text_encoder.encode([bank.captions[0]])[0]
    need = int(np.median([bank.clip_length(c) for c in range(len(bank))])) + 1
    ranked = bank.query(q, k=2 * len(bank), min_length=need, margin=10.0)
    long_enough = [m.length >= need for m in ranked]
    assert any(long_enough) and long_enough == sorted(long_enough, reverse=True) and len(ranked) == 2 * len(bank)
    assert bank.query(q, k=3, margin=0.0)[0].score == max(m.score for m in ranked)
    # clips come back as the real joints (float16 offsets from the pelvis: sub-millimetre)
    real = np.load(tiny_data / "new_joints" / f"{bank.clip_ids[0]}.npy")
    assert np.abs(bank.joints(0) - real).max() < 1e-3
    mirrored = bank.joints(0, mirror=True)
    assert np.allclose(mirrored[:, 0, 0], -real[:, 0, 0], atol=1e-3)


def test_the_kind_classifier_keeps_the_sides_apart(pipe_and_bank, tmp_path: Path):
    """The bank's kind classifier (fitted on its own captions at build time) names the kind of
    each caption's clip, a mirrored clip's kind has its sides swapped, it survives save / load,
    and a bank without it (as built before it) still loads and ranks by similarity alone."""
    from omni.retrieval import KIND_WEIGHT
    from safetensors.torch import load_file, save_file

    pipe, bank, folder, _ = pipe_and_bank
    assert bank.kinds is not None and len(bank.kinds) >= 2
    emb = pipe.text_encoder.encode(bank.captions)
    right = 0
    for i, caption in enumerate(bank.captions):
        probs = bank.kind_probs(emb[i])
        assert probs.shape == (len(bank.kinds),) and probs.sum() == pytest.approx(1.0, abs=1e-6)
        right += bank.kinds[int(np.argmax(probs))] == bank.kind_of(int(bank.caption_clip[i]), bool(bank.caption_mirror[i]))
    assert right / len(bank.captions) >= 0.95
    sided = [c for c in range(len(bank)) if bank.kind_of(c, False) != bank.kind_of(c, True)]
    assert sided, "the tiny dataset has a clip whose mirror is another kind (a side)"
    from omni.data.captions import mirrored_content
    c = sided[0]
    assert bank.kind_of(c, True) == mirrored_content(bank.kind_of(c, False))
    # relevance = similarity + KIND_WEIGHT x the kind's probability
    q = emb[0]
    cos = (torch.nn.functional.normalize(bank.caption_emb, dim=-1) @ torch.nn.functional.normalize(q, dim=0)).numpy()
    kind = bank.pair_kind[bank.caption_clip, bank.caption_mirror.astype(int)]
    assert np.allclose(bank.caption_scores(q), cos + KIND_WEIGHT * bank.kind_probs(q)[kind], atol=1e-5)
    # an older bank without the classifier: similarity alone
    old = tmp_path / "old"
    old.mkdir()
    tensors = {k: v for k, v in load_file(str(folder / "retrieval_bank.safetensors")).items()
               if k not in ("pair_kind", "kind_weight", "kind_bias")}
    save_file(tensors, str(old / "retrieval_bank.safetensors"), metadata={"format": "omnicontrol-studio/retrieval-bank/1"})
    import json
    meta = json.loads((folder / "retrieval_bank.json").read_text())
    meta.pop("kinds")
    (old / "retrieval_bank.json").write_text(json.dumps(meta))
    plain = RetrievalBank.load(old)
    assert plain.kinds is None and plain.kind_probs(q) is None and plain.kind_of(0, False) is None
    assert np.allclose(plain.caption_scores(q), cos, atol=1e-5)
    with pytest.raises(ValueError, match="kind classifier"):
        RetrievalBank(bank.pelvis, bank.local, bank.offsets, bank.clip_ids, bank.captions, bank.caption_clip,
                      bank.caption_mirror, bank.caption_emb, "minilm", bank.fingerprint, bank.kinds,
                      bank.pair_kind[:-1], bank.kind_weight, bank.kind_bias)


def test_named_side_reads_one_side_only():
    from omni.data.captions import mentions_side, named_side, swap_sides

    assert named_side("a man walks ahead, angling off to his left") == "left"
    assert named_side("Waves the RIGHT hand") == "right" and named_side("drifts leftwards") == "left"
    assert named_side("turns left, then right") is None and named_side("a person bows") is None
    assert named_side("jumps right away") is None and named_side("a bright light, rightly so") is None
    assert mentions_side("turns left, then right") and mentions_side("drifts leftwards")
    assert not mentions_side("a person bows") and not mentions_side("jumps right away")
    for text in ("waves the left hand", "walks forward and drifts right"):
        assert named_side(swap_sides(text)) != named_side(text) is not None



def test_named_hands_reads_one_hand_or_both():
    from omni.data.captions import named_hands

    for text in ("a woman waves bye-bye with one hand", "waves his right hand", "waves a hand to say goodbye",
                 "lifts her left arm up", "a one-handed wave"):
        assert named_hands(text) == "one", text
    for text in ("someone says goodbye, waving both arms", "raises both of his hands", "a two-handed swing",
                 "Both hands are up"):
        assert named_hands(text) == "both", text
    for text in ("a man waves farewell to a friend", "claps his hands", "holds the handrail",
                 "raises one hand, then both hands"):
        assert named_hands(text) is None, text

def test_named_styles_reads_the_manner_words():
    from omni.data.captions import named_styles

    assert named_styles("someone says goodbye, waving both arms timidly") == {"not-confident"}
    assert named_styles("a tired man walks") == {"tired", "exhausted"} and named_styles("like a child") == {"childish"}
    # no style: plain prompts, the subjects users type, action words ("a lively dance", "walks slowly")
    for text in ("a person waves", "a woman walks across the room", "a man is running fast",
                 "does a lively dance routine", "strolls slowly", "an athlete runs at full stride"):
        assert named_styles(text) == frozenset(), text



def test_caption_styles_reads_the_phrases_captions_are_written_with():
    from omni.data.captions import caption_styles, captions_for

    assert caption_styles("a person raises both hands and waves bye-bye with their chest out.") == {"proud"}
    assert caption_styles("Wearily, someone walks.") == {"tired", "exhausted"}
    assert caption_styles("An elderly person walks") == {"old", "elderly"}
    assert caption_styles("in a relaxed way, the person waves.") == {"normal"}
    # an action word is no manner ("lively dance"); a generic subject is no style
    assert caption_styles("someone does a lively dance routine") == frozenset()
    assert caption_styles("the person bows in a lively way") == {"active"}
    # every caption of a styled take names its style (its manner phrase or its subject) or none
    for style in ("sad", "proud", "childish", "giant"):
        captions = captions_for("walk", style, "dataset-1")
        assert all(caption_styles(c) in (frozenset(), {style}) for c in captions), captions
        assert any(caption_styles(c) == {style} for c in captions), captions


def test_a_caption_of_a_style_not_asked_for_ranks_lower(pipe_and_bank):
    """A prompt naming no style takes STYLE_PENALTY off every caption naming a style other than
    normal, of a kind that has unstyled captions too, and nothing off the rest; a prompt naming a
    style spares that style's captions."""
    from omni.data.captions import caption_styles, named_styles
    from omni.retrieval import STYLE_PENALTY

    pipe, bank, _, _ = pipe_and_bank
    styles = [caption_styles(c) - {"normal"} for c in bank.captions]
    styled = np.array([bool(s) for s in styles])
    assert styled.any() and not styled.all(), "the tiny dataset has styled and unstyled captions"
    kinds = bank.caption_kind
    has_plain = np.array([bool((~styled & (kinds == k)).any()) for k in kinds])
    penalised = styled & has_plain
    assert np.array_equal(bank.style_penalised, penalised)
    q = pipe.text_encoder.encode(["a person walks"])[0]
    drop = bank.caption_scores(q) - bank.caption_scores(q, "a person walks")
    assert np.allclose(drop[penalised], STYLE_PENALTY) and np.allclose(drop[~penalised], 0.0)
    style = sorted(next(s for s in styles if s))[0]
    word = next(w for w in ("sadly", "tiredly", "happily", "angrily", "proudly", "timidly", "like a child",
                            "like a giant", "energetically", "in a feminine way", "like an old person",
                            "in a youthful way", "in a masculine way", "like a thug", "theatrically")
                if style in named_styles(w))
    drop = bank.caption_scores(q) - bank.caption_scores(q, f"a person walks {word}")
    spared = np.array([bool(s & named_styles(word)) for s in styles])
    assert spared.any() and np.allclose(drop[spared | ~penalised], 0.0)
    assert np.allclose(drop[penalised & ~spared], STYLE_PENALTY)


def test_a_caption_of_the_other_side_is_ruled_out(pipe_and_bank):
    """A prompt naming one side takes SIDE_PENALTY off every caption naming the other side, and
    nothing off the rest; a prompt naming no side ranks as before."""
    from omni.data.captions import named_styles
    from omni.retrieval import SIDE_PENALTY

    pipe, bank, _, _ = pipe_and_bank
    lefts = [i for i, side in enumerate(bank.caption_side)   # no style or hands words: only the side differs
             if side == "left" and not named_styles(bank.captions[i]) and not bank.caption_hands[i]]
    rights = set(i for i, side in enumerate(bank.caption_side) if side == "right")
    assert lefts and rights, "the tiny dataset has captions of both sides"
    prompt = bank.captions[lefts[0]]
    q = pipe.text_encoder.encode([prompt])[0]
    sideless, worded = bank.caption_scores(q, "a person bows"), bank.caption_scores(q, prompt)  # neither names a style
    drop = sideless - worded
    assert np.allclose(drop[sorted(rights)], SIDE_PENALTY) and np.allclose(np.delete(drop, sorted(rights)), 0.0)
    # the best matches for a left-sided prompt are never captions of the right side
    for m in bank.query(q, k=3, prompt=prompt):
        assert bank.caption_side[bank.captions.index(m.caption)] != "right", m.caption



def test_a_mirror_twin_is_as_relevant_to_a_prompt_naming_no_side(pipe_and_bank):
    """A clip and its mirror image of one kind score alike for a prompt that mentions no side
    (their captions were drawn apart), each the better of the two; twins of two kinds (a left and
    a right wave) and any pair for a prompt naming a side keep their own captions' scores."""
    pipe, bank, _, _ = pipe_and_bank
    same = (bank.pair_kind[:, 0] == bank.pair_kind[:, 1]) & (bank.pair_kind[:, 0] >= 0)
    assert same.any() and not same.all(), "the tiny dataset has symmetric and sided kinds"

    def own(prompt):   # each pair's best caption of its own
        q = pipe.text_encoder.encode([prompt])[0]
        scores, out = bank.caption_scores(q, prompt), np.full((len(bank), 2), -np.inf)
        np.maximum.at(out, (bank.caption_clip, bank.caption_mirror.astype(int)), scores)
        return q, out

    q, mine = own("a person bows")
    shared, idx = bank.text_scores(q, "a person bows")
    best = np.maximum(mine[:, 0], mine[:, 1])[:, None]
    assert np.allclose(shared, np.where(same[:, None], best, mine))
    assert np.allclose(shared, bank.caption_scores(q, "a person bows")[idx])   # the caption it was given
    q, mine = own("a person waves the left hand")
    assert np.allclose(bank.text_scores(q, "a person waves the left hand")[0], mine)


def test_variations_start_from_the_starts_in_turn(pipe_and_bank):
    """Variation i starts from the (seed + i)-th of the prompt's starts (cycling), so variations
    cover them and seed 0 takes the best; as before, variation i is the run of seed + i alone."""
    from omni.pipeline import RETRIEVAL_MARGIN

    pipe, bank, _, _ = pipe_and_bank
    pipe.retrieval_bank = bank
    try:
        for prompt in bank.captions[:: max(1, len(bank.captions) // 8)]:
            starts = bank.starts(pipe.text_encoder.encode([prompt])[0], 40, margin=RETRIEVAL_MARGIN, prompt=prompt)
            _, report = pipe.retrieval_init(prompt, 40, 3, 5, 40)
            assert [(r["clip"], r["mirrored"]) for r in report] == [
                (bank.clip_ids[starts[k % len(starts)].clip], starts[k % len(starts)].mirror) for k in (5, 6, 7)]
            assert pipe.retrieval_init(prompt, 40, 1, 6, 40)[1] == report[1:2]
        assert max(len(bank.starts(pipe.text_encoder.encode([p])[0], 40, margin=RETRIEVAL_MARGIN, prompt=p))
                   for p in bank.captions) >= 2
    finally:
        pipe.retrieval_bank = None


def test_a_caption_of_the_other_number_of_hands_is_ruled_out(pipe_and_bank):
    """A prompt naming one hand takes HANDS_PENALTY off every caption naming both (and the
    reverse), nothing off the rest; its best matches never name the other number."""
    from omni.retrieval import HANDS_PENALTY

    pipe, bank, _, _ = pipe_and_bank
    both = bank.caption_hands == "both"
    one = bank.caption_hands == "one"
    assert both.any() and one.any(), "the tiny dataset has one- and two-handed captions"
    for prompt, other in (("a person waves goodbye with one hand", both), ("a person waves both hands", one)):
        q = pipe.text_encoder.encode([prompt])[0]
        drop = bank.caption_scores(q, "a person bows") - bank.caption_scores(q, prompt)
        assert np.allclose(drop[other], HANDS_PENALTY) and np.allclose(drop[~other], 0.0), prompt
        for m in bank.query(q, k=3, prompt=prompt):
            assert not other[bank.captions.index(m.caption)], (prompt, m.caption)


def test_a_window_of_a_gesture_begins_with_it(pipe_and_bank):
    """RetrievalBank.window, no control: a clip whose pelvis stays put (a raise, a wave: below
    ``IN_PLACE_SPEED_M_S``) is cut from its first frame whatever the generator, where its action
    starts; a gait or a sequence that steps about (a kick, a dance) from a random one."""
    from omni.retrieval import IN_PLACE_SPEED_M_S, Start, pelvis_speed

    _, bank, _, _ = pipe_and_bank
    seen = {True: 0, False: 0}
    for c in range(len(bank)):
        joints = bank.joints(c, False)
        n = len(joints) // 2
        if n < 24:
            continue
        gesture = pelvis_speed(joints) < IN_PLACE_SPEED_M_S
        begins = {bank.window(Start(c, False, None, None, 0.0, "", {}), n, np.random.default_rng(s))[1]
                  .split()[1].split("..")[0] for s in range(6)}
        assert begins == {"0"} if gesture else len(begins) > 1, (c, gesture, begins)
        seen[gesture] += 1
    assert seen[True] and seen[False], "the tiny bank has gestures and clips that travel"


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
        res = pipe.generate(bank.captions[0], preset="fast", length=40, seed=1, free_init_strength=0.5,
                            progress=lambda s, n, p: steps.append(n))
        assert res.settings["init"] == "retrieval" and steps[0] == PRESETS["fast"].steps // 2  # half the steps
        assert res.settings["init_strength_used"] == 0.5      # no control: the free strength
        keyed = pipe.generate(bank.captions[0], preset="fast", length=40, seed=1, init_strength=0.3,
                              control={"length": 40, "joints": {"pelvis": [[39, 0.0, 0.9, 1.0]]}},
                              progress=lambda s, n, p: steps.append(n))
        assert keyed.settings["init_strength_used"] == 0.3 and steps[-1] == 3       # 3 of fast's 10 steps
        used = res.settings["retrieved"][0]
        assert used["caption"] == bank.captions[0] and used["clip"] in bank.clip_ids
        assert used["kind"] == bank.kind_of(bank.clip_ids.index(used["clip"]), used["mirrored"])
        with pytest.raises(ValueError, match="init_strength"):
            pipe.generate("x", preset="fast", init="retrieval", init_strength=0.0)
        with pytest.raises(ValueError, match="init"):
            pipe.generate("x", preset="fast", init="bank")
        with pytest.raises(ValueError, match="init_fit"):   # a noise start picks no clip
            pipe.generate("x", preset="fast", init="noise", init_fit=False)
        # a control picks the start by its fit; init_fit=False by the prompt alone (as without one)
        control = {"joints": {"pelvis": [[39, 0.0, 0.9, 1.5]]}}
        fitted = pipe.generate(bank.captions[0], control=control, preset="fast", length=40, seed=1)
        worded = pipe.generate(bank.captions[0], control=control, preset="fast", length=40, seed=1, init_fit=False)
        assert "pace_cost" in fitted.settings["retrieved"][0] and fitted.settings["init_fit"]
        assert worded.settings["retrieved"][0]["caption"] == bank.captions[0]
        assert "pace_cost" not in worded.settings["retrieved"][0]
        # the paper preset never retrieves
        assert pipe.check_inputs("x", None, 40, 0, 1, "paper", 2, None, {})[2]["init"] == "noise"
    finally:
        pipe.retrieval_bank = None


def test_a_control_picks_the_clip_that_already_meets_it(pipe_and_bank):
    """Control-aware retrieval: keyframes cut from one bank clip (placed as the sampler places a
    start) are met best by that clip, at that window; a pelvis route picks a clip that walks."""
    from omni.motion.representation import features_to_joints, joints_to_features

    pipe, bank, _, _ = pipe_and_bank
    clip = int(np.argmax([bank.clip_length(c) for c in range(len(bank))]))
    n = min(bank.clip_length(clip) - 9, 60)
    captions = [c for c, k, m in zip(bank.captions, bank.caption_clip, bank.caption_mirror) if k == clip and m]
    placed = features_to_joints(torch.as_tensor(joints_to_features(bank.joints(clip, True)[8:8 + n + 1]))).numpy()
    mask = np.zeros((n, 22, 3), bool)
    mask[::7, [20, 21, 10]] = True                     # wrists and a foot, no pelvis route
    target = np.where(mask, placed, 0.0)
    fit, start = bank.control_fit(target, mask, n, stride=4)
    assert fit[clip, 1] < 0.02 and start[clip, 1] == 8
    assert np.unravel_index(np.argmin(fit), fit.shape) == (clip, 1)
    pooled = pipe.text_encoder.encode([captions[0]])[0]      # the prompt shortlists; the fit picks
    best = bank.starts(pooled, n, target, mask)[0]
    assert (best.clip, best.mirror, best.frame) == (clip, True, 8) and best.fit["fit_m"] < 0.02
    with pytest.raises(ValueError, match="no keyframe"):
        bank.control_fit(target, np.zeros_like(mask), n)
    # keyframes no clip comes near (a wrist 1.5 m above the head) pick by the prompt alone
    far = np.zeros_like(mask)
    far[n // 2, 21, 1] = True
    high = np.zeros((n, 22, 3))
    high[n // 2, 21, 1] = 3.0
    alone = bank.starts(pooled, n, high, far)
    assert alone[0].fit == {} and alone[0].frame is None
    assert [s.clip for s in alone] == [s.clip for s in bank.starts(pooled, n)]
    # a pelvis route: the start is laid onto it (walked), ranked by pace
    route = np.zeros((n, 22, 3), bool)
    route[n - 1, 0, [0, 2]] = True
    goal = np.zeros((n, 22, 3))
    goal[n - 1, 0] = [0.0, 0.9, 1.5]
    back = bank.backwardness()
    assert back.shape == (len(bank),) and ((back >= 0) & (back <= 1)).all()
    walk = bank.starts(pooled, n, goal, route)[0]
    assert walk.path is not None and "pace_cost" in walk.fit
    joints, how = bank.window(walk, n, np.random.default_rng(0))
    assert how.startswith("walked") and joints.shape == (n + 1, 22, 3)
    assert np.allclose(joints[n - 1, 0, [0, 2]], [0.0, 1.5])


def test_a_free_sample_keeps_its_clips_fast_motion():
    """free_edit_hz: a sample with no control is its start plus the network's edit low-passed
    (the edit's spectrum above twice the cutoff is gone, below it kept); a controlled sample,
    or free_edit_hz None, is the network's output; each report entry says which."""
    from omni.guidance import GUIDED_FEATURES
    from omni.pipeline import OmniControlPipeline

    g = torch.Generator().manual_seed(0)
    start, x0 = torch.randn(2, 80, 263, generator=g), torch.randn(2, 80, 263, generator=g)
    report = [{}, {}]
    out = OmniControlPipeline._free_edit(x0, start, report, [80, 60], {"free_edit_hz": 1.0}, [False, True])
    assert [r["edit_hz"] for r in report] == [1.0, None]
    assert torch.equal(out[1], x0[1]) and torch.equal(out[0, :, GUIDED_FEATURES:], x0[0, :, GUIDED_FEATURES:])
    power = lambda e: torch.fft.rfft(e, dim=0).abs() ** 2                     # noqa: E731
    freq = torch.fft.rfftfreq(80, 1 / 20)
    kept = power(out[0, :, :GUIDED_FEATURES] - start[0, :, :GUIDED_FEATURES])
    whole = power(x0[0, :, :GUIDED_FEATURES] - start[0, :, :GUIDED_FEATURES])
    assert kept[freq > 2.0].sum() < 0.01 * whole[freq > 2.0].sum()
    assert kept[freq < 0.3].sum() > 0.5 * whole[freq < 0.3].sum()
    untouched = OmniControlPipeline._free_edit(x0, start, [{}, {}], [80, 80], {"free_edit_hz": None}, [False, False])
    assert torch.equal(untouched, x0)
