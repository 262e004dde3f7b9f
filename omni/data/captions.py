"""Natural, varied captions for the mocap labels, and HumanML3D-style ``word/POS`` tokens.

The Bandai takes carry only a (content, style) label pair and the CMU trials a short
description ("walk", "run/jog", ...). HumanML3D trains on several free-form captions per clip,
so :func:`captions_for` turns one label pair into 3+ paraphrases that mention both *what* is done
and *how*. The phrases were written after looking at the takes (root path, hand heights):

- ``bye`` is a goodbye wave with (mostly) the right hand; ``byebye`` waves both hands.
- ``guide`` extends the right hand to show someone the way; ``respond`` raises the left hand
  high above the head (as if answering); ``call`` leans forward, then raises a hand to call
  someone over.
- ``walk-left`` / ``walk-right`` walk forward *diagonally* (about 20 deg off the facing, with
  no body turn), whereas dataset-2's ``walk-turn-left/right`` turn about 90 deg while walking.
- ``kick`` is a sequence of high right-leg kicks with several full turns; ``slash`` swings an
  imaginary sword with both hands; ``dance-short`` is a one-minute dance with spins.

Mirrored clips (left/right swapped in the motion) get the same captions with every ``left`` and
``right`` swapped, which is consistent because every side-specific phrase names the side.
"""
from __future__ import annotations

import random
import re
import zlib
from typing import Sequence

# ----------------------------------------------------------------------------- phrase tables
# Action phrases are third-person singular verb phrases; "{pos}" is the subject's possessive.
_WALK = ["walks forward", "strolls ahead", "walks straight ahead", "walks along at an easy pace",
         "takes a few steps forward"]
_RUN = ["runs forward", "jogs ahead", "runs straight ahead", "runs forward at a steady pace"]
_WALK_DIAG_LEFT = ["walks diagonally forward to the left", "walks forward while drifting to the left",
                   "walks ahead, veering off to the left", "walks forward and to the left at an angle"]
_TURN_LEFT = ["walks forward and turns left", "walks and makes a left turn",
              "turns to the left while walking", "walks ahead, then turns left",
              "walks in a curve to the left"]
_WAVE_LEFT = ["waves {pos} left hand", "waves with {pos} left hand", "raises {pos} left hand and waves",
              "waves hello with {pos} left hand"]
_RAISE_LEFT = ["raises {pos} left hand", "lifts {pos} left arm up", "puts {pos} left hand up in the air",
               "raises {pos} left arm above {pos} head"]
_DANCE = ["dances", "performs a dance", "dances and spins around", "moves rhythmically as if to music",
          "does a lively dance routine"]


def swap_sides(text: str) -> str:
    """Swap every ``left``/``right`` (and ``leftward``/``rightward``) word, keeping case."""
    def repl(m: re.Match) -> str:
        side, rest = m.group(1), m.group(2)
        other = "right" if side.lower() == "left" else "left"
        return (other.capitalize() if side[0].isupper() else other) + rest
    return re.sub(r"\b([Ll]eft|[Rr]ight)((?:wards?)?)\b", repl, text)


def _sides(text: str) -> set[str]:
    """The sides ``text`` names ("left" / "right": the words :func:`swap_sides` swaps, any case;
    "right away / now" is no side)."""
    text = re.sub(r"\bright (?:away|now)\b", " ", text, flags=re.IGNORECASE)
    return {m.lower() for m in re.findall(r"\b(left|right)(?:wards?)?\b", text, flags=re.IGNORECASE)}


def named_side(text: str) -> str | None:
    """``"left"`` or ``"right"`` when ``text`` names that side and not the other, else None
    ("turns left, then right" names no one side)."""
    sides = _sides(text)
    return sides.pop() if len(sides) == 1 else None


def mentions_side(text: str) -> bool:
    """Whether ``text`` names any side ("turns left, then right" does)."""
    return bool(_sides(text))


_BOTH_HANDS = re.compile(r"\b(?:both|two)(?: of (?:his|her|their))? (?:hands|arms)\b|\bboth-handed\b|\btwo-handed\b",
                         re.IGNORECASE)
_ONE_HAND = re.compile(r"\b(?:one|a|single|left|right|his|her|their|the) (?:hand|arm)\b(?!s)|\bone-handed\b",
                       re.IGNORECASE)


def named_hands(text: str) -> str | None:
    """``"both"`` when ``text`` names both hands or arms ("waving both arms", "two-handed"),
    ``"one"`` when it names a single one ("with one hand", "his right arm", "a hand"), else None
    (neither, or both kinds of phrase: "raises one hand, then both hands")."""
    both, one = bool(_BOTH_HANDS.search(text)), bool(_ONE_HAND.search(text))
    return "both" if both and not one else "one" if one and not both else None


CONTENT_PHRASES: dict[str, dict[str, list[str]]] = {
    "dataset-1": {
        "walk": _WALK,
        "run": _RUN,
        "dash": ["sprints forward", "dashes ahead", "runs forward as fast as possible",
                 "makes a quick dash forward"],
        "walk-back": ["walks backwards", "steps backwards", "walks backward without turning around",
                      "retreats backwards step by step"],
        "walk-left": _WALK_DIAG_LEFT,
        "walk-right": [swap_sides(p) for p in _WALK_DIAG_LEFT],
        "bow": ["bows", "bows politely", "bends forward in a bow", "takes a bow", "bows at the waist"],
        "bye": ["waves goodbye with {pos} right hand", "waves goodbye", "raises {pos} right hand and waves goodbye",
                "says goodbye with a wave of the hand", "waves a hand to say goodbye"],
        "byebye": ["waves goodbye with both hands", "waves both hands to say goodbye",
                   "raises both hands and waves bye-bye", "says goodbye, waving both arms"],
        "guide": ["gestures with {pos} right hand to show the way", "guides another person, pointing the way with an open hand",
                  "motions with {pos} right arm to show someone where to go", "gestures to direct someone this way"],
        "respond": ["raises {pos} left hand high to answer", "puts {pos} hand up to respond",
                    "raises a hand above {pos} head as if answering", "lifts {pos} left arm to reply"],
        "call": ["calls out to someone", "calls someone over", "beckons someone to come closer",
                 "calls to somebody and gestures for them to come"],
        "punch": ["throws punches", "punches the air", "throws a series of punches", "punches forward like a boxer"],
        "kick": ["kicks the air", "throws a series of kicks", "kicks high like a martial artist",
                 "does several high kicks with {pos} right leg"],
        "slash": ["slashes with an imaginary sword", "swings a sword with both hands",
                  "makes slashing motions with both arms", "cuts through the air as if holding a sword"],
        "dance-long": _DANCE,
        "dance-short": _DANCE,
    },
    "dataset-2": {
        "walk": _WALK,
        "walk-turn-left": _TURN_LEFT,
        "walk-turn-right": [swap_sides(p) for p in _TURN_LEFT],
        "run": _RUN,
        "wave-both-hands": ["waves both hands", "waves with both hands above {pos} head",
                            "raises both arms and waves", "waves both arms in the air"],
        "wave-left-hand": _WAVE_LEFT,
        "wave-right-hand": [swap_sides(p) for p in _WAVE_LEFT],
        "raise-up-both-hands": ["raises both hands", "lifts both arms up over {pos} head",
                                "puts both hands up in the air", "raises both arms high"],
        "raise-up-left-hand": _RAISE_LEFT,
        "raise-up-right-hand": [swap_sides(p) for p in _RAISE_LEFT],
    },
}

# Style: manner phrases (usable after any action) and subjects the style implies, with pronoun.
_OLD = (["like an old person", "slowly, like an elderly person", "in an elderly manner", "with the care of an old person"],
        [("an elderly person", "their"), ("an old person", "their")])
_TIRED = (["wearily", "tiredly", "as if exhausted", "with a tired, heavy body"],
          [("a tired person", "their"), ("an exhausted person", "their")])
_MASC = (["in a masculine way", "with a manly swagger", "in a strong, masculine manner"], [("a man", "his")])
_ACTIVE = (["energetically", "actively", "full of energy", "in a lively way"], [("an energetic person", "their")])
STYLE_PHRASES: dict[str, tuple[list[str], list[tuple[str, str]]]] = {
    "normal": (["normally", "in a relaxed way", "calmly", "in an ordinary way"], []),
    "happy": (["happily", "cheerfully", "in a cheerful mood", "joyfully"],
              [("a happy person", "their"), ("a cheerful person", "their")]),
    "sad": (["sadly", "in a sad, dejected way", "gloomily", "with a sad look"], [("a sad person", "their")]),
    "angry": (["angrily", "in an angry mood", "furiously", "with angry force"], [("an angry person", "their")]),
    "proud": (["proudly", "with {pos} chest out", "in a proud manner", "confidently and proudly"],
              [("a proud person", "their")]),
    "not-confident": (["timidly", "hesitantly", "without confidence", "nervously"],
                      [("a timid person", "their"), ("an insecure person", "their")]),
    "masculinity": _MASC,
    "masculine": _MASC,
    "feminine": (["in a feminine way", "gracefully, in a feminine manner", "with feminine poise"],
                 [("a woman", "her")]),
    "childish": (["like a child", "in a childish way", "playfully, like a kid"], [("a playful person", "their")]),
    "youthful": (["in a youthful way", "with youthful energy", "lightly, like a young person"],
                 [("a young person", "their")]),
    "old": _OLD,
    "elderly": _OLD,
    "tired": _TIRED,
    "exhausted": (["as if exhausted", "wearily", "completely worn out", "with a tired, heavy body"],
                  [("an exhausted person", "their"), ("a worn-out person", "their")]),
    "active": _ACTIVE,
    "musical": (["theatrically, like in a musical", "in a musical style", "with theatrical flair",
                 "like a performer in a musical"], []),
    "giant": (["like a giant", "with heavy, lumbering movements like a giant", "like a huge, heavy giant"],
              [("a giant", "their")]),
    "chimpira": (["like a thug", "in a thuggish way", "with a swaggering, thug-like attitude", "like a street punk"],
                 [("a thug", "their")]),
}
STYLES: dict[str, tuple[str, ...]] = {
    "dataset-1": ("normal", "happy", "sad", "angry", "proud", "not-confident", "masculinity", "feminine",
                  "childish", "old", "tired", "active", "musical", "giant", "chimpira"),
    "dataset-2": ("active", "elderly", "exhausted", "feminine", "masculine", "normal", "youthful"),
}
GENERIC_SUBJECTS: tuple[tuple[str, str], ...] = (("a person", "their"), ("someone", "their"),
                                                 ("the person", "their"), ("somebody", "their"))

# CMU descriptions: ',' separates successive actions, '/' alternatives of one action.
CMU_PHRASES: dict[str, list[str]] = {
    "walk": ["walks forward", "walks", "strolls along", "takes a walk", "walks at a steady pace"],
    "run": ["runs", "runs forward", "runs ahead", "runs at a good pace"],
    "jog": ["jogs", "jogs forward", "jogs at an easy pace", "runs at a jogging pace"],
    "jump": ["jumps", "jumps up", "hops up"],
    "balance": ["balances", "keeps {pos} balance", "holds {pos} balance"],
    "slow walk": ["walks slowly", "strolls slowly", "walks at a slow pace"],
    "brisk walk": ["walks briskly", "walks quickly", "walks at a brisk pace"],
    "walk on uneven terrain": ["walks over uneven ground", "walks carefully across uneven terrain",
                               "walks on bumpy ground"],
    "stride": ["strides", "walks with long strides", "strides forward"],
    "exaggerated stride": ["walks with exaggerated strides", "takes big exaggerated steps",
                           "strides with exaggerated steps"],
}


# Words of the style tables that say nothing about a style ("in a ... way", "like a ...") or
# name no one style's manner ("man" / "woman" are subjects users type without asking for one).
_STYLE_FILLER = frozenset({"a", "an", "and", "as", "if", "in", "like", "of", "the", "with", "way", "manner",
                           "mood", "look", "body", "movements", "attitude", "person", "man", "woman", "{pos}",
                           "full", "completely", "care", "force", "style", "strong", "street"})


def _style_words() -> dict[str, frozenset[str]]:
    """Word -> the styles whose manner phrases or implied subjects use it (``STYLE_PHRASES``),
    leaving out filler and every word of an action phrase ("does a lively dance routine",
    "walks slowly" name no style)."""
    def words(text: str) -> set[str]:
        return set(re.findall(r"[a-z{}-]+", text.lower()))

    action = set().union(*(words(p) for table in CONTENT_PHRASES.values() for ps in table.values() for p in ps),
                         *(words(p) for ps in CMU_PHRASES.values() for p in ps))
    out: dict[str, set[str]] = {}
    for style, (manners, subjects) in STYLE_PHRASES.items():
        for text in manners + [subject for subject, _ in subjects]:
            for w in words(text) - _STYLE_FILLER - action:
                out.setdefault(w, set()).add(style)
    return {w: frozenset(v) for w, v in out.items()}


def named_styles(text: str) -> frozenset[str]:
    """The Bandai styles a free text (a prompt) names by a word of their manner phrases or
    subjects ("timidly" -> not-confident, "a tired man" -> tired / exhausted, "like a child" ->
    childish); empty for a text that names none ("a person waves")."""
    found = [_STYLE_WORDS[w] for w in re.findall(r"[a-z-]+", text.lower()) if w in _STYLE_WORDS]
    return frozenset().union(*found)


def caption_styles(caption: str) -> frozenset[str]:
    """The styles whose manner phrase or implied subject a caption of :func:`captions_for`
    contains verbatim ("... waves bye-bye with their chest out" -> proud, "a man bows" ->
    masculine / masculinity); "normal" for its manner phrases ("calmly"); empty for none."""
    found = [_STYLE_OF_PHRASE[m.lower()] for m in _STYLE_PHRASE_PATTERN.findall(caption)]
    return frozenset().union(*found)


def _style_phrases() -> dict[str, frozenset[str]]:
    """Every manner phrase and implied subject (``{pos}`` spelled out) -> the styles using it."""
    out: dict[str, set[str]] = {}
    for style, (manners, subjects) in STYLE_PHRASES.items():
        for phrase in manners + [subject for subject, _ in subjects]:
            for pos in (("his", "her", "their") if "{pos}" in phrase else ("",)):
                out.setdefault(phrase.replace("{pos}", pos).lower(), set()).add(style)
    return {p: frozenset(v) for p, v in out.items()}


_STYLE_OF_PHRASE = _style_phrases()
# one alternation, longest phrases first ("as if exhausted" before a shorter phrase inside it)
_STYLE_PHRASE_PATTERN = re.compile(r"\b(" + "|".join(re.escape(p) for p in sorted(_STYLE_OF_PHRASE, key=len, reverse=True))
                                   + r")\b", re.IGNORECASE)
_STYLE_WORDS = _style_words()


def _content_key(s: str) -> str:
    return str(s).strip().lower().replace("_", "-").replace(" ", "-")


def infer_dataset(content: str, style: str | None) -> str:
    """The Bandai dataset whose labels contain ``content`` and ``style``; 'cmu' when style is None."""
    if style is None:
        return "cmu"
    c, s = _content_key(content), _content_key(style)
    for name in ("dataset-2", "dataset-1"):
        if c in CONTENT_PHRASES[name] and s in STYLES[name]:
            return name
    raise ValueError(f"no Bandai dataset has content {content!r} with style {style!r}")


def _cmu_actions(description: str) -> list[str]:
    """Verb phrases for one CMU description such as 'walk, exaggerated stride' or 'run/jog'."""
    desc = " ".join(str(description).lower().split())
    if not desc:
        raise ValueError("CMU description is empty")
    if desc == "run/jog":  # a jog: the brief's reading of CMU's "run/jog"
        return CMU_PHRASES["jog"] + ["runs at a jogging pace"]
    steps: list[list[str]] = []
    for part in (p.strip() for p in desc.split(",")):
        if not part:
            continue
        alts: list[str] = []
        for alt in (a.strip() for a in part.split("/")):
            alts += CMU_PHRASES.get(alt, [f"performs a {alt} motion"])
        steps.append(list(dict.fromkeys(alts)))
    if len(steps) == 1:
        return steps[0]
    # successive actions: pair the i-th phrasing of each step so the number of variants stays small
    n = max(len(s) for s in steps)
    return [" and then ".join(s[i % len(s)] for s in steps) for i in range(n)]


def _labels_rng(*labels: object) -> random.Random:
    # deterministic per label set (crc32, not hash(): hash() is salted per process)
    return random.Random(zlib.crc32("|".join(map(str, labels)).encode()))


def _sentence(text: str) -> str:
    text = " ".join(text.split()).replace(" ,", ",")
    return text.rstrip(".") + "."


def captions_for(content: str, style: str | None = None, dataset: str | None = None, mirrored: bool = False,
                 rng: random.Random | None = None, n: int = 6) -> list[str]:
    """``n`` (>= 3) distinct natural captions for one labelled motion.

    content: a Bandai content label ("walk-turn-left") or, for ``dataset='cmu'``, the CMU
    description ("walk, exaggerated stride"). style: a Bandai style label (None for CMU).
    dataset: 'dataset-1', 'dataset-2' or 'cmu' (inferred from the labels when None).
    mirrored: swap left/right in every caption (for the mirrored copy of the motion).
    rng: a ``random.Random``; None gives captions that depend only on the labels.
    Every caption names the action, and (unless the style is 'normal') the style.
    """
    if n < 3:
        raise ValueError(f"n must be at least 3 captions, got {n}")
    dataset = infer_dataset(content, style) if dataset is None else str(dataset).strip().lower()
    rng = rng if rng is not None else _labels_rng(content, style, dataset)
    if dataset == "cmu":
        actions, manners, style_subjects = _cmu_actions(content), [], []
    elif dataset in CONTENT_PHRASES:
        c, s = _content_key(content), _content_key(style if style is not None else "normal")
        if c not in CONTENT_PHRASES[dataset]:
            raise ValueError(f"unknown content {content!r} for {dataset}; expected one of "
                             f"{', '.join(CONTENT_PHRASES[dataset])}")
        if s not in STYLES[dataset]:
            raise ValueError(f"unknown style {style!r} for {dataset}; expected one of {', '.join(STYLES[dataset])}")
        actions = CONTENT_PHRASES[dataset][c]
        manners, style_subjects = STYLE_PHRASES[s]
        if s == "normal":  # a 'normal' style needs no manner in most captions
            manners = manners + ["", ""]
    else:
        raise ValueError(f"unknown dataset {dataset!r}; expected 'dataset-1', 'dataset-2' or 'cmu'")

    # style-implied subjects ("an elderly person") only without a manner phrase, which would repeat them
    subjects = list(GENERIC_SUBJECTS)
    templates = ["{subj} {act} {man}", "{man_cap}, {subj} {act}", "{subj} {act}, {man}"]
    if style_subjects:
        templates.insert(1, "{ssubj} {act}")
    if not manners:  # CMU: no style, the action alone
        templates = ["{subj} {act}"]
    out: list[str] = []
    act_order = rng.sample(actions, len(actions))
    man_order = rng.sample(manners, len(manners)) if manners else [""]
    for attempt in range(20 * n):
        if len(out) >= n:
            break
        tpl = templates[attempt % len(templates)]
        act = act_order[attempt % len(act_order)]
        man = man_order[(attempt + attempt // len(man_order)) % len(man_order)]
        if not man and "{man" in tpl and tpl != templates[0]:
            tpl = templates[0]  # "Normally, ..." style fronting needs a manner phrase
        subj, pos = rng.choice(subjects)
        ssubj, spos = rng.choice(style_subjects) if style_subjects else (subj, pos)
        if tpl.startswith("{ssubj}"):
            subj, pos = ssubj, spos
        text = tpl.format(subj=subj, ssubj=ssubj, act=act, man=man, man_cap=man)
        text = _sentence(text.format(pos=pos))
        if mirrored:
            text = swap_sides(text)
        if text not in out:
            out.append(text)
    if len(out) < 3:
        raise ValueError(f"could not build 3 distinct captions for {content!r}/{style!r}")
    return out


# ----------------------------------------------------------------------------- POS tokens
# A small rule-based tagger for HumanML3D's ``word/POS`` token field (spaCy's universal tags,
# lemmatised words, punctuation dropped). Our captions use a closed vocabulary, so a lexicon plus
# suffix rules is exact for them; unknown words default to NOUN (or ADV for -ly).
_LEX: dict[str, str] = {}
for _tag, _words in {
    "DET": "a an the some his her their its both each every this that several",
    "PRON": "someone somebody they them it he she something anyone who",
    "ADP": "with to in on over across like at along of above through for as into off without around by",
    "CCONJ": "and or but",
    "SCONJ": "if while because",
    "ADV": "forward ahead backwards backward straight then high up out away back again very fast quickly "
           "slowly diagonally there here well",
    "ADJ": "left right happy sad angry proud old elderly young masculine manly feminine heavy huge long big "
           "quick steady slow brisk uneven imaginary open strong tired exhausted energetic cheerful lively "
           "theatrical few normal relaxed ordinary timid insecure playful childish youthful musical "
           "dejected angry easy good exaggerated bumpy rhythmic thuggish thug-like worn-out lumbering "
           "martial hello bye-bye",
    "NOUN": "person man woman hand arm leg head chest way manner mood look force confidence child kid "
            "poise swagger energy flair performer giant thug punk series boxer artist sword air angle curve "
            "pace step motion ground terrain stride balance body care routine music somebody",
}.items():
    for _w in _words.split():
        _LEX.setdefault(_w, _tag)
_VERB_LEMMAS = set(
    "walk stroll take run jog sprint dash step retreat bow bend wave raise say gesture guide point motion "
    "put lift answer reply respond call beckon come throw punch kick do swing make cut hold slash dance "
    "perform move spin turn veer drift jump hop balance keep stride show go direct".split())
_NOUN_OR_VERB = {"wave", "step", "walk", "bow", "kick", "punch", "dance", "turn", "call", "run", "jump",
                 "motion", "gesture", "stride", "balance"}


def _lemma_verb(word: str) -> str | None:
    cands = [word]
    if word.endswith("ies"):
        cands.append(word[:-3] + "y")
    if word.endswith("es"):
        cands.append(word[:-2])
    if word.endswith("s"):
        cands.append(word[:-1])
    if word.endswith("ing"):
        cands += [word[:-3], word[:-3] + "e", word[:-4]]
    if word.endswith("ed"):
        cands += [word[:-2], word[:-1], word[:-3]]
    irregular = {"took": "take", "ran": "run", "threw": "throw", "made": "make", "did": "do", "does": "do",
                 "kept": "keep", "held": "hold", "bent": "bend", "said": "say", "came": "come", "went": "go"}
    if word in irregular:
        return irregular[word]
    return next((c for c in cands if c in _VERB_LEMMAS), None)


def pos_tokens(caption: str) -> list[str]:
    """HumanML3D ``word/POS`` tokens of a caption, e.g. 'a person waves.' -> ['a/DET', 'person/NOUN', 'wave/VERB']."""
    words = re.findall(r"[a-z]+(?:[-'][a-z]+)*", caption.lower())
    if not words:
        raise ValueError(f"caption {caption!r} has no words")
    out: list[str] = []
    prev = ""
    for w in words:
        verb = _lemma_verb(w)
        noun = w[:-1] if w.endswith("s") and _LEX.get(w[:-1]) == "NOUN" else w
        if verb is not None and (verb in _NOUN_OR_VERB or noun == verb) and prev in ("DET", "ADJ"):
            tag, lemma = "NOUN", verb
        elif w in _LEX:
            tag, lemma = _LEX[w], w
        elif verb is not None:
            tag, lemma = "VERB", verb
        elif _LEX.get(noun) == "NOUN":
            tag, lemma = "NOUN", noun
        elif w.endswith("ly"):
            tag, lemma = "ADV", w
        else:
            tag, lemma = "NOUN", w
        out.append(f"{lemma}/{tag}")
        prev = tag
    return out


def humanml_text_line(caption: str, start: float = 0.0, end: float = 0.0) -> str:
    """One ``texts/<id>.txt`` line: ``caption#tokens#from#to`` (0.0/0.0 = the whole clip)."""
    caption = " ".join(caption.replace("#", " ").split())
    return f"{caption}#{' '.join(pos_tokens(caption))}#{start:.1f}#{end:.1f}"


def all_labels() -> list[tuple[str, str, str]]:
    """Every (dataset, content, style) combination the Bandai tables cover."""
    return [(d, c, s) for d in ("dataset-1", "dataset-2") for c in CONTENT_PHRASES[d] for s in STYLES[d]]


def mirrored_content(content: str) -> str:
    """The label of a content after a left/right mirror ('wave-left-hand' -> 'wave-right-hand')."""
    return swap_sides(_content_key(content).replace("-", " ")).replace(" ", "-")


# CMU descriptions are free text ("walk on uneven terrain", "run/jog"): the action word decides.
CMU_ACTION_WORDS: tuple[tuple[str, str], ...] = (("jump", "jump"), ("run", "run"), ("jog", "run"),
                                                 ("walk", "walk"), ("stride", "walk"))


def cmu_action(description: str) -> str | None:
    """The action of a CMU description: 'jump' for anything with 'jump', 'run' for 'run' or
    'jog', 'walk' for 'walk' or 'stride' (first match in that order); None otherwise."""
    text = str(description).strip().lower()
    return next((label for word, label in CMU_ACTION_WORDS if word in text), None)


def motion_kind(entry: dict, mirrored: bool) -> str | None:
    """The kind of motion of one clip from its ``meta.json`` entry: its content label, sides
    swapped for a mirrored clip ('wave-left-hand' -> 'wave-right-hand'); None without a content.
    The dataset is not part of it: a CMU walk and a Bandai walk are both walks (with it, a prompt
    worded like the CMU captions only ever retrieved CMU's short walks); a CMU description is
    reduced to its action (:func:`cmu_action`: "run/jog" is a run, not a kind of its own)."""
    content = str(entry.get("content") or "").strip().lower()
    if entry.get("dataset") == "cmu":
        content = cmu_action(content) or content
    content = content.replace(" ", "-").replace("_", "-")
    if not content:
        return None
    return mirrored_content(content) if mirrored else content


__all__: Sequence[str] = ("captions_for", "pos_tokens", "humanml_text_line", "swap_sides", "named_side", "mentions_side",
                          "named_styles", "caption_styles",
                          "infer_dataset", "mirrored_content", "motion_kind", "cmu_action", "CMU_ACTION_WORDS",
                          "all_labels", "CONTENT_PHRASES", "STYLE_PHRASES", "STYLES")
