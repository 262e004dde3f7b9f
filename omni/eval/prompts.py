"""User-style prompts per action label, written by hand for the quality report.

These are how people type requests into the studio, deliberately *not* our caption templates
(``omni.data.captions``): other verbs and verb forms ("is running", "jogs quickly"), other
subjects ("a boxer", "a sprinter"), other phrasings of the side ("the right arm", "his left
hand"). ``tests/test_quality.py`` checks that no prompt is a training caption and that none
contains a multi-word action phrase of the templates verbatim. Four phrasings per label; the
report generates each with several seeds and checks the label's probe (``omni.eval.probes``).
"""
from __future__ import annotations

from .probes import ACTION_LABELS

USER_PROMPTS: dict[str, tuple[str, ...]] = {
    "walk": ("a man is walking at a normal pace", "someone goes for a walk in a straight line",
             "person walking casually", "a woman walks across the room"),
    "run": ("someone jogs quickly", "a man is running fast", "a person running in a straight line",
            "an athlete runs at full stride"),
    "dash": ("a sprinter bursts forward at top speed", "someone races as fast as they can",
             "a person sprinting hard", "a man dashes off in a hurry"),
    "walk_back": ("a person backs up slowly", "someone is walking in reverse",
                  "a man moves backward while still facing ahead", "a woman backs away a few paces"),
    "walk_left": ("someone walks at an angle toward the left", "a person heads diagonally to their left while walking",
                  "a man walks ahead, angling off to his left", "a woman walks on a slant to the left"),
    "walk_right": ("someone walks at an angle toward the right",
                   "a person heads diagonally to their right while walking",
                   "a man walks ahead, angling off to his right", "a woman walks on a slant to the right"),
    "turn_left": ("a person is walking and turns to their left", "someone walking takes a left turn",
                  "a man changes direction to the left as he walks", "a woman walks and curves around to the left"),
    "turn_right": ("a person is walking and turns to their right", "someone walking takes a right turn",
                   "a man changes direction to the right as he walks",
                   "a woman walks and curves around to the right"),
    "wave_left": ("a man is waving his left hand", "someone greets a friend by waving the left hand",
                  "a person waving with the left arm", "a woman holds up her left hand and waves it side to side"),
    "wave_right": ("a man is waving his right hand", "someone greets a friend by waving the right hand",
                   "a person waving with the right arm", "a woman holds up her right hand and waves it side to side"),
    "wave_both": ("a fan is waving both hands excitedly", "someone is waving both hands in greeting",
                  "a person waving both arms over the head", "a woman waves with both arms held high"),
    "raise_left": ("someone puts the left arm up", "a person holds the left hand up high",
                   "a student sticks the left hand up", "the man lifts his left hand over his head"),
    "raise_right": ("someone puts the right arm up", "a person holds the right hand up high",
                    "a student sticks the right hand up", "the man lifts his right hand over his head"),
    "raise_both": ("someone throws both arms up in the air", "a person holds both hands up high",
                   "a man lifts both arms toward the sky", "a woman reaches up with both hands"),
    "bow": ("a person bows down in respect", "someone bends at the waist to greet a guest",
            "a man takes a deep bow", "a woman bows to the audience"),
    "bye": ("a person says bye with a wave", "someone waves to say see you later",
            "a man waves farewell to a friend", "a woman waves bye-bye with one hand"),
    "byebye": ("someone says farewell waving both arms", "a person waves bye with both hands",
               "a child says bye, waving both hands", "a man bids goodbye with both hands waving"),
    "kick": ("a fighter kicks high with his right leg", "someone kicks", "a person delivers a high kick",
             "a karate student kicks forward"),
    "punch": ("a boxer punches", "someone is punching", "a man throws a jab and a hook",
              "a person boxes an invisible opponent"),
    "slash": ("a samurai swings his katana", "someone slashes with a sword held in two hands",
              "a knight chops down with a two-handed sword", "a person strikes with a sword"),
    "dance": ("a person dances happily", "someone is dancing and spinning", "a dancer performs on stage",
              "a woman dances to the music"),
    "jump": ("a person jumps in place", "someone jumps high into the air", "a man leaps off the ground",
             "a kid is jumping on the spot"),
}
assert set(USER_PROMPTS) == set(ACTION_LABELS)
