"""The shipped default checkpoint: it loads with no argument and meets its keyframes."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from omni.checkpoint import DEFAULT_CHECKPOINT_DIR
from omni.pipeline import OmniControlPipeline
from omni.sampling import DEFAULT_FREE_EDIT_HZ, DEFAULT_FREE_INIT_STRENGTH, DEFAULT_INIT_STRENGTH


@pytest.fixture(scope="module")
def pipe():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield OmniControlPipeline.from_pretrained()
    torch.set_num_threads(threads)


def test_default_checkpoint_is_shipped_with_a_model_card():
    for name in ("config.json", "model.safetensors", "Mean.npy", "Std.npy", "Mean_raw.npy", "Std_raw.npy",
                 "MODEL_CARD.md"):
        assert (DEFAULT_CHECKPOINT_DIR / name).is_file(), name
    card = (DEFAULT_CHECKPOINT_DIR / "MODEL_CARD.md").read_text()
    assert "CC BY-NC 4.0" in card and "non-commercial" in card.lower()


def test_default_model_generates_a_short_motion_that_meets_its_keyframes(pipe):
    control = {"length": 60, "joints": {"pelvis": [[0, 0, 0.9, 0], [30, 0.0, 0.9, 0.8], [59, 0.0, 0.9, 1.6]],
                                         "right_wrist": [{"frame": 40, "y": 1.5}]}}
    res = pipe.generate("a person walks forward and raises the right hand", control=control, seed=0,
                        preset="default")
    assert res.joints.shape == (1, 60, 22, 3)
    assert np.isfinite(res.joints).all()
    assert res.metrics[0]["num_keyframes"] == 4
    assert res.metrics[0]["max_error_m"] < 0.05, res.keyframe_errors[0]
    # a plausible body: the head is above the pelvis, the feet near the floor
    head, pelvis = res.joints[0, :, 15, 1], res.joints[0, :, 0, 1]
    assert (head > pelvis + 0.3).all()
    assert res.joints[0, :, [10, 11], 1].min() > -0.15


# The shipped model from hand-written user prompts (not caption templates): each shows the asked
# action by its kinematic probe (omni/eval/probes.py). Fixed seed, `fast` preset, CPU. Kicks are
# not here: the model does not kick yet (4 kick clips in our data) — a known miss of issue 8,
# measured per label in docs/RESULTS.md. Runs come out slow (1.2-1.5 m/s at seeds 0-3 where real runs
# go 2.1-2.6 and the probe asks 1.3): "someone jogs quickly" came out at 1.24 m/s with this model.
PROBED = [("walk", "a man is walking at a normal pace"), ("run", "a man is running fast"),
          ("wave_right", "a man is waving his right hand"), ("raise_both", "someone throws both arms up in the air"),
          ("jump", "a person jumps in place"), ("walk_back", "a person backs up slowly"),
          ("bow", "a person bows down in respect")]


@pytest.mark.parametrize("label,prompt", PROBED, ids=[p[0] for p in PROBED])
def test_shipped_model_shows_the_asked_action(pipe, label, prompt):
    from omni.eval.probes import run_probe

    res = pipe.generate(prompt, length=120, seed=0, preset="fast")
    result = run_probe(label, res.joints[0])
    assert result.passed, (label, prompt, result)


@pytest.mark.parametrize("example", ["kick_readme", "lift_box"])
def test_shipped_model_meets_sparse_control_without_a_spike(pipe, example):
    """The README's own kick example and the lift-box preset: keys met within 1 cm and no
    keyframe whose second difference exceeds what real motion of that joint shows."""
    import json
    from pathlib import Path

    if example == "kick_readme":
        prompt, control, length = "a person kicks", {"joints": {"left_foot": [[30, 0, 1.0, 1.0]]}}, 120
    else:
        data = json.loads((Path(__file__).resolve().parents[1] / "examples" / "lift_box.json").read_text())
        prompt, control, length = data["prompt"], data["control"], None
    res = pipe.generate(prompt, control=control, length=length, seed=0, preset="default")
    m = res.metrics[0]
    assert m["mean_error_m"] < 0.01 and m["keyframe_spike_share"] == 0.0, m
    assert m["bone_length_cv"] < 0.02, m


def test_shipped_model_variation_is_its_own_run(pipe):
    """The studio's Variations: with a retrieval start, spatial guidance and foot cleanup, sample 1
    of a two-variation run is bit for bit the single run with seed + 1 (issue 10 item 14)."""
    control = {"length": 60, "joints": {"pelvis": [[0, 0, 0.9, 0], [59, 0.0, 0.9, 1.2]]}}
    kw = dict(control=control, preset="fast", foot_cleanup=True)
    two = pipe.generate("a person walks forward", seed=3, num_samples=2, **kw)
    alone = pipe.generate("a person walks forward", seed=4, **kw)
    assert two.settings["init"] == "retrieval"
    assert two.settings["retrieved"][1] == alone.settings["retrieved"][0]
    assert np.array_equal(two.joints[1], alone.joints[0])


def test_shipped_model_walks_a_sketched_route(pipe):
    """Official demo 1 (a violinist's pelvis on a dense circle): the start is a real walk laid
    onto the circle and, with route_legs, its legs stay a walk (the supporting foot changes sides
    ~1.4 times a second) while the network makes the body for the prompt; without them the legs
    step less and skate more (measured 1.23 / s with DDIM 20, 1.03 with DDPM 50's 25 calls)."""
    import json
    from pathlib import Path

    from omni.eval.realism import contact_alternations_per_s

    data = json.loads((Path(__file__).resolve().parents[1] / "examples" / "pelvis_circle.json").read_text())
    walked = pipe.generate(data["prompt"], control=data["control"], seed=0, preset="default")
    glide = pipe.generate(data["prompt"], control=data["control"], seed=0, preset="default", route_legs=False)
    assert walked.settings["route_legs"] and walked.settings["retrieved"][0]["borrowed"]
    steps, fewer = (contact_alternations_per_s(r.joints[0]) for r in (walked, glide))
    assert steps > 1.3 and steps > fewer + 0.1, (steps, fewer)
    assert walked.metrics[0]["foot_skating_ratio"] < glide.metrics[0]["foot_skating_ratio"]
    assert walked.metrics[0]["mean_error_m"] < 0.05, walked.metrics[0]


def test_a_running_prompt_runs_its_route_on_real_legs(pipe):
    """A route walked by the prompt's own kind of motion (a run along six pelvis keys) keeps the
    real run's legs too: left to the network, its run drifted off the route and the guidance
    dragged the body back over planted feet (skating 0.96, supporting foot changing sides 0.7 / s;
    with the legs 0.45 and 1.7 / s, the real clip 0.32)."""
    import json
    from pathlib import Path

    from omni.eval.realism import contact_alternations_per_s

    data = json.loads((Path(__file__).resolve().parents[1] / "examples" / "proud_run.json").read_text())
    ran = pipe.generate(data["prompt"], control=data["control"], seed=0, preset="default")
    slid = pipe.generate(data["prompt"], control=data["control"], seed=0, preset="default", route_legs=False)
    picked = ran.settings["retrieved"][0]
    assert picked["walked"] and not picked["borrowed"] and picked["kind"] == "run", picked
    assert ran.metrics[0]["foot_skating_ratio"] < 0.6 < slid.metrics[0]["foot_skating_ratio"]
    assert contact_alternations_per_s(ran.joints[0]) > contact_alternations_per_s(slid.joints[0]) + 0.5
    assert ran.metrics[0]["mean_error_m"] < 0.01, ran.metrics[0]


def _legs_kept_or_not(pipe, prompt: str, option: str, **also):
    """``prompt`` with the start's legs kept (the default) and with ``option`` off (and ``also``)."""
    kept = pipe.generate(prompt, length=120, seed=0, preset="default")
    free = pipe.generate(prompt, length=120, seed=0, preset="default", **{option: False}, **also)
    assert kept.settings["retrieved"][0]["legs_kept"] and not free.settings["retrieved"][0]["legs_kept"]
    assert kept.settings[option] and not free.settings[option]
    return kept, free


def test_a_standing_prompt_keeps_its_start_s_still_legs(pipe):
    """No control and a start that stands in place: the start's legs and root are kept (as a
    walked route keeps its walk), so the knees and feet are as still as a real standing person's
    instead of trembling by millimetres and the feet no longer creep; a control, or a start that
    travels (a jump), leaves the legs to the network."""
    def legs_accel(joints):   # m/s², knees, ankles and feet
        legs = joints[:, [4, 5, 7, 8, 10, 11]]
        return float(np.linalg.norm(legs[2:] - 2 * legs[1:-1] + legs[:-2], axis=-1).mean() * 20 ** 2)

    prompt = "someone puts the right arm up"
    still, free = _legs_kept_or_not(pipe, prompt, "still_legs", free_edit_hz=None)   # the network's legs
    assert still.settings["retrieved"][0]["stands"]
    assert legs_accel(still.joints[0]) < 0.5 * legs_accel(free.joints[0]), (legs_accel(still.joints[0]),
                                                                           legs_accel(free.joints[0]))
    feet = still.joints[0][:, [7, 8, 10, 11]]
    assert np.linalg.norm(feet - feet[:1], axis=-1).max() < 0.15     # planted, as the start's
    jump = pipe.generate("a person jumps in place", length=120, seed=0, preset="default")
    assert not jump.settings["retrieved"][0]["stands"] and not jump.settings["retrieved"][0]["legs_kept"]
    keyed = pipe.generate(prompt, length=120, seed=0, preset="default",
                          control={"length": 120, "joints": {"right_wrist": [[60, -0.2, 1.7, 0.2]]}})
    assert not keyed.settings["retrieved"][0]["legs_kept"]


def test_a_walking_prompt_keeps_its_start_s_stepping_legs(pipe):
    """No control and a start that travels: the start's legs and root are kept, so a sprint
    steps as the real sprint it started from (stance feet still, feet changing sides) instead of
    the network's glide (its whole output: free_edit_hz, which keeps the clip's fast motion,
    also off); a control, or a start that stands, leaves this to the other rules."""
    from omni.eval.realism import contact_alternations_per_s

    prompt = "a person sprinting hard"
    ran, slid = _legs_kept_or_not(pipe, prompt, "gait_legs", free_edit_hz=None)
    assert ran.settings["retrieved"][0]["gait"]
    assert ran.metrics[0]["foot_skating_ratio"] < 0.15 < 0.2 < slid.metrics[0]["foot_skating_ratio"]
    assert contact_alternations_per_s(ran.joints[0]) > 2.0 > contact_alternations_per_s(slid.joints[0]) + 0.8
    wave = pipe.generate("a man waves with his right hand", length=120, seed=0, preset="default")
    assert not wave.settings["retrieved"][0]["gait"]
    keyed = pipe.generate(prompt, length=120, seed=0, preset="default",
                          control={"length": 120, "joints": {"right_wrist": [[60, 0.0, 1.2, 3.0]]}})
    assert not keyed.settings["retrieved"][0]["legs_kept"]
    # a prompt alone starts nearer its clip than a control, which needs room to reach its keys
    assert (ran.settings["init_strength_used"], keyed.settings["init_strength_used"]) == (
        DEFAULT_FREE_INIT_STRENGTH, DEFAULT_INIT_STRENGTH)


def test_a_styled_kind_is_not_handed_to_another_kind(pipe):
    """Every bow in the shipped bank is a styled take (its plain bow is a test take): an unstyled
    bow prompt still starts from a bow, not from the best plain clip of another kind (it started
    from a plain raise of both hands while the style penalty applied to every styled caption)."""
    for prompt in ("someone bends at the waist to greet a guest", "a person bows down in respect"):
        _, report = pipe.retrieval_init(prompt, 120, 1, 0, 120)
        assert report[0]["kind"] == "bow", (prompt, report[0])


def test_a_free_sample_keeps_its_clips_flicks_not_the_networks_tremor(pipe):
    """No control: the network's edit of its start is kept below free_edit_hz and the clip's
    faster motion is the clip's. Whole, the edit adds a 3-4 Hz tremor to the resting hand of a
    goodbye (its acceleration about doubles over the start's) and damps the wave's flicks."""
    from omni.eval.probes import run_probe
    from omni.eval.smoothness import mean_acceleration
    from omni.motion.representation import features_to_joints

    prompt, length, seed = "a woman waves bye-bye with one hand", 134, 2
    kept = pipe.generate(prompt, length=length, seed=seed, preset="default")
    whole = pipe.generate(prompt, length=length, seed=seed, preset="default", free_edit_hz=None)
    assert kept.settings["retrieved"][0]["edit_hz"] == kept.settings["free_edit_hz"] == DEFAULT_FREE_EDIT_HZ
    assert whole.settings["retrieved"][0]["edit_hz"] is None
    init, _ = pipe.retrieval_init(prompt, length, 1, seed, length)
    start = features_to_joints(pipe.feature_norm.denormalize(init[0, :length].numpy()))
    accel = {k: float(mean_acceleration(j[None])[0]) for k, j in
             (("start", start), ("kept", kept.joints[0]), ("whole", whole.joints[0]))}
    assert accel["kept"] < 1.3 * accel["start"] < 1.3 * 1.3 * accel["start"] < accel["whole"], accel
    assert run_probe("bye", kept.joints[0]).passed
