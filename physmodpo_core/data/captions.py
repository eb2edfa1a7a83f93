"""Natural-language captions from (content, style) labels.

:func:`make_captions` turns a content label (``walk``, ``wave-right-hand``,
``backflip`` ...) and a style label (``old``, ``tired``, ``happy`` ...) into a
few varied captions ("an elderly person waves the right hand", "someone walks
forward energetically"). The choice is deterministic for a given seed and
clip name.
"""

from __future__ import annotations

import hashlib
import random

__all__ = ["CONTENT_PHRASES", "STYLE_SUBJECTS", "STYLE_ADVERBS", "make_captions", "canonical_content",
           "canonical_style"]

# Each content label: verb phrases in the third person ("walks forward").
CONTENT_PHRASES: dict[str, tuple[str, ...]] = {
    # Bandai-Namco dataset-1
    "walk": ("walks forward", "walks straight ahead", "takes a walk forward"),
    "walk-back": ("walks backwards", "steps backwards", "walks backward a few steps"),
    "walk-left": ("walks to the left", "walks sideways to the left", "steps to the left"),
    "walk-right": ("walks to the right", "walks sideways to the right", "steps to the right"),
    "run": ("runs forward", "jogs forward", "runs straight ahead"),
    "dash": ("dashes forward", "sprints forward", "runs forward at full speed"),
    "bow": ("bows", "takes a bow", "bows politely"),
    "bye": ("waves goodbye", "says bye with a wave", "waves a hand to say bye"),
    "guide": ("gestures to guide someone the way", "points the way with an arm", "shows someone where to go"),
    "byebye": ("waves bye-bye with a big wave", "waves goodbye repeatedly", "waves farewell enthusiastically"),
    "respond": ("responds with a gesture", "reacts to someone calling", "answers with a nod and a gesture"),
    "call": ("calls someone over", "beckons someone to come", "waves someone over"),
    "punch": ("throws punches", "punches forward", "throws a few punches"),
    "kick": ("kicks", "kicks forward with a leg", "throws a kick"),
    "slash": ("slashes with a sword", "swings a sword", "makes slashing moves with a blade"),
    "dance-long": ("dances", "performs a long dance", "dances for a while"),
    "dance-short": ("dances briefly", "performs a short dance", "does a quick dance"),
    # Bandai-Namco dataset-2
    "walk-turn-left": ("walks and turns left", "walks forward then turns to the left", "turns left while walking"),
    "walk-turn-right": ("walks and turns right", "walks forward then turns to the right",
                        "turns right while walking"),
    "wave-left-hand": ("waves the left hand", "waves with the left hand", "raises the left hand and waves"),
    "wave-right-hand": ("waves the right hand", "waves with the right hand", "raises the right hand and waves"),
    "wave-both-hands": ("waves both hands", "waves with both hands", "waves both arms in the air"),
    "raise-up-left-hand": ("raises the left hand", "lifts the left hand up", "puts the left hand up"),
    "raise-up-right-hand": ("raises the right hand", "lifts the right hand up", "puts the right hand up"),
    "raise-up-both-hands": ("raises both hands", "lifts both hands up", "puts both hands in the air"),
    # DeepMimic (PyBullet humanoid3d clips)
    "backflip": ("does a backflip", "performs a back flip", "flips backwards"),
    "cartwheel": ("does a cartwheel", "performs a cartwheel", "cartwheels to the side"),
    "crawl": ("crawls on hands and knees", "crawls forward", "crawls on the floor"),
    "dance_a": ("dances", "performs a dance", "dances energetically"),
    "dance_b": ("dances", "performs a dance routine", "dances with big arm moves"),
    "getup_facedown": ("gets up from lying face down", "stands up from the floor, face down",
                       "pushes up from the ground and stands"),
    "getup_faceup": ("gets up from lying on the back", "stands up from lying face up",
                     "sits up and gets to the feet"),
    "jump": ("jumps", "jumps forward", "leaps forward"),
    "roll": ("rolls on the floor", "does a forward roll", "rolls forward and stands"),
    "spin": ("spins around", "turns around on the spot", "does a spin"),
    "spinkick": ("does a spinning kick", "spins and kicks", "performs a spin kick"),
}

# Style -> noun phrases for the subject, and adverbs / trailing phrases.
STYLE_SUBJECTS: dict[str, tuple[str, ...]] = {
    # The labels say how someone moves, never who they are: no gender or age is invented for a
    # neutral style, and the gendered styles describe a manner, not a person.
    "normal": ("a person", "someone", "a human"),
    "happy": ("a happy person", "a cheerful person", "someone in a good mood"),
    "sad": ("a sad person", "an unhappy person", "someone who feels down"),
    "angry": ("an angry person", "a furious person", "someone in a bad temper"),
    "proud": ("a proud person", "a self-confident person", "someone full of pride"),
    "not-confident": ("a shy person", "an insecure person", "someone lacking confidence"),
    "masculinity": ("a person with a masculine manner", "a macho person", "someone with a manly bearing"),
    "masculine": ("a person with a masculine manner", "a macho person", "someone with a manly bearing"),
    "feminine": ("a person with a feminine manner", "a graceful person", "someone with a feminine manner"),
    "childish": ("a child", "a playful kid", "someone acting like a child"),
    "youthful": ("a young person", "a youthful person", "a teenager"),
    "old": ("an elderly person", "an old person", "someone elderly"),
    "elderly": ("an elderly person", "an old person", "someone elderly"),
    "tired": ("a tired person", "an exhausted person", "someone worn out"),
    "exhausted": ("an exhausted person", "a tired person", "someone worn out"),
    "active": ("an energetic person", "a lively person", "an active person"),
    "musical": ("a person", "a performer", "someone"),
    "giant": ("a giant", "a huge heavy person", "someone big and heavy"),
    "chimpira": ("a thug", "a swaggering punk", "a street tough"),
}
STYLE_ADVERBS: dict[str, tuple[str, ...]] = {
    "normal": ("", "normally", "casually"),
    "happy": ("happily", "cheerfully", "joyfully"),
    "sad": ("sadly", "gloomily", "with the head down"),
    "angry": ("angrily", "furiously", "aggressively"),
    "proud": ("proudly", "with the chest out", "confidently"),
    "not-confident": ("timidly", "hesitantly", "without confidence"),
    "masculinity": ("in a masculine way", "with a manly swagger", "firmly"),
    "masculine": ("in a masculine way", "with a manly swagger", "firmly"),
    "feminine": ("in a feminine way", "gracefully", "elegantly"),
    "childish": ("like a child", "playfully", "in a childish way"),
    "youthful": ("in a youthful way", "with youthful energy", "lightly"),
    "old": ("slowly", "stiffly", "like an old person"),
    "elderly": ("slowly", "stiffly", "like an old person"),
    "tired": ("wearily", "slowly", "with tired steps"),
    "exhausted": ("wearily", "slowly", "with tired steps"),
    "active": ("energetically", "actively", "with lots of energy"),
    "musical": ("rhythmically", "as in a musical", "theatrically"),
    "giant": ("heavily", "with heavy steps", "ponderously"),
    "chimpira": ("with a swagger", "like a thug", "in a cocky, threatening way"),
}

_ALIASES = {"children": "childish", "child": "childish", "dance": "dance-long", "dancea": "dance_a",
            "danceb": "dance_b"}


def canonical_content(label: str) -> str:
    s = str(label).strip().lower()
    for prefix in ("dataset-1_", "dataset-2_", "humanoid3d_"):
        if s.startswith(prefix):
            s = s[len(prefix):]
    s = _ALIASES.get(s, s)
    if s not in CONTENT_PHRASES:
        raise KeyError(f"no captions for content label {label!r}")
    return s


def canonical_style(label: str | None) -> str:
    if label is None or label == "":
        return "normal"
    s = str(label).strip().lower()
    for prefix in ("dataset-1_", "dataset-2_"):
        if s.startswith(prefix):
            s = s[len(prefix):]
    s = _ALIASES.get(s, s)
    if s not in STYLE_SUBJECTS:
        raise KeyError(f"no captions for style label {label!r}")
    return s


def _rng(seed: int, key: str) -> random.Random:
    h = hashlib.sha256(f"{seed}:{key}".encode()).digest()
    return random.Random(int.from_bytes(h[:8], "little"))


def make_captions(content: str, style: str | None = "normal", n: int = 3, seed: int = 0,
                  key: str = "") -> list[str]:
    """``n`` distinct captions for a clip; deterministic in (content, style, n, seed, key)."""
    c = canonical_content(content)
    s = canonical_style(style)
    rng = _rng(seed, f"{key}|{c}|{s}")
    phrases = CONTENT_PHRASES[c]
    subjects = STYLE_SUBJECTS[s]
    adverbs = STYLE_ADVERBS[s]
    candidates = []
    for subj in subjects:
        for ph in phrases:
            for adv in adverbs:
                if s != "normal" and not adv and subj in STYLE_SUBJECTS["normal"]:
                    continue
                if adv and s != "normal" and subj not in STYLE_SUBJECTS["normal"] and rng.random() < 0.5:
                    adv = ""  # "an elderly person waves" needs no second style word
                text = f"{subj} {ph}" + (f" {adv}" if adv else "")
                candidates.append(text)
    for subj in ("someone", "a person"):
        for ph in phrases:
            for adv in adverbs:
                if adv:
                    candidates.append(f"{subj} {ph} {adv}")
    uniq = sorted(set(candidates))
    rng.shuffle(uniq)
    return uniq[:n]
