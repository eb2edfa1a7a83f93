"""YAML run specs: composition of plugins and settings.

A spec is a YAML mapping. Every plugin slot has the same shape
``{name: ..., params: {...}}``; ``rewards`` is a list of such slots. The
settings sections (``data``, ``training``, ``evaluation``) are validated
against the dataclasses below. Example::

    name: quickstart
    seed: 0
    embodiment: {name: smpl}
    generator: {name: omnicontrol, params: {checkpoint: default}}
    tracker: {name: mujoco-wbc}
    rewards:
      - {name: track}
      - {name: slide, params: {h0: 0.05, v0: 0.5}}
    selector: {name: dominance}
    data: {split: test, n_prompts: 8}
    training: {rounds: 1, k: 4, beta: 20.0, lambda_sft: 2.0}

Loading happens in two stages, so that errors are precise:

1. :func:`parse_spec` reads the YAML and checks its structure and settings;
2. :func:`resolve_spec` looks every plugin up in a registry and validates its
   params against the plugin's declared dataclass.

Every error is a :class:`SpecError` naming the file, the key and, where there
is one, the plugin, with a close match suggested for misspelt names.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from .params import SpecError, params_to_dict, suggest, validate_params
from .registry import Registry, RegistryError, get_registry

__all__ = [
    "DataSettings", "TrainingSettings", "EvaluationSettings", "Slot", "Spec", "ResolvedSpec",
    "parse_spec", "load_spec", "resolve_spec", "spec_with_overrides", "SLOTS",
]

#: slot key in the YAML -> plugin kind; "rewards" holds a list.
SLOTS = {"embodiment": "embodiment", "generator": "generator", "tracker": "tracker",
         "rewards": "reward", "selector": "selector"}


@dataclass(frozen=True)
class DataSettings:
    """Which motions and prompts a run uses."""

    dataset: str = "default"  #: "default" (the embedded set) or a path to a motions .npz
    split: Literal["train", "val", "test"] = "test"
    train_split: Literal["train", "val", "test"] = "train"
    n_prompts: int = 0  #: 0 = every clip of the split
    max_frames: int = 196  #: condition length cap (frames at 30 fps)
    control_joints: tuple[str, ...] = ()  #: joints whose targets become spatial control ("cross" if empty)
    control_density: float = 0.25  #: share of frames with a control target
    seed: int = 0

    def __post_init__(self):
        if self.n_prompts < 0 or self.max_frames <= 0 or not 0.0 <= self.control_density <= 1.0:
            raise ValueError("n_prompts >= 0, max_frames > 0 and 0 <= control_density <= 1 are required")


@dataclass(frozen=True)
class TrainingSettings:
    """The PhysMoDPO rounds and the Diffusion-DPO optimiser."""

    rounds: int = 3
    k: int = 12  #: candidates per condition
    beta: float = 20.0
    lambda_sft: float = 2.0
    dpo_weight: float = 1.0  #: 0 gives the SFT baseline on the same pairs
    lr: float = 1e-5
    weight_decay: float = 0.0
    batch_size: int = 16
    steps: int = 200  #: optimiser steps per round
    max_epochs: float = 0.0  #: at most this many passes over a round's pairs (fewer steps when pairs are few; 0 = no cap)
    warmup_steps: int = 20
    grad_clip: float = 1.0
    train_params: str = "all"  #: parameter group handed to Generator.trainable_parameters
    sample_steps: int = 50  #: DDIM steps when sampling (sets the generator's ``sample_steps`` param if it has one)

    def __post_init__(self):
        if self.rounds < 0 or self.k < 2 or self.batch_size < 1 or self.steps < 0 or self.warmup_steps < 0:
            raise ValueError("rounds >= 0, k >= 2, batch_size >= 1, steps >= 0, warmup_steps >= 0 are required")
        if self.max_epochs < 0:
            raise ValueError(f"max_epochs must be >= 0, got {self.max_epochs}")
        if self.beta <= 0 or self.lambda_sft < 0 or self.lr <= 0 or self.grad_clip <= 0:
            raise ValueError("beta > 0, lambda_sft >= 0, lr > 0 and grad_clip > 0 are required")


@dataclass(frozen=True)
class EvaluationSettings:
    """What ``physmodpo evaluate`` computes after tracking."""

    split: Literal["train", "val", "test"] = "test"
    n_prompts: int = 0
    batch_size: int = 32  #: R-precision batch
    diversity_pairs: int = 300
    success_threshold: float = 0.5  #: metres, maximum body error
    rows: tuple[str, ...] = ("real", "baseline", "base", "sft", "physmodpo")
    videos: int = 3
    seed: int = 0


_SETTINGS = {"data": DataSettings, "training": TrainingSettings, "evaluation": EvaluationSettings}
_TOP = ("name", "seed", "description", *SLOTS, *_SETTINGS, "ablation")


@dataclass(frozen=True)
class Slot:
    """One plugin slot as written in the spec (params not yet validated)."""

    kind: str
    name: str
    params: dict
    key: str  #: where it stands in the spec, e.g. "rewards[1]"


@dataclass(frozen=True)
class Spec:
    """A parsed spec: structure and settings checked, plugins not yet looked up."""

    path: str
    name: str
    seed: int
    description: str
    slots: dict[str, Any]  #: slot key -> Slot, or list[Slot] for "rewards"
    data: DataSettings
    training: TrainingSettings
    evaluation: EvaluationSettings
    raw: dict = field(repr=False, default_factory=dict)
    #: ``physmodpo ablate`` variants: swap key -> list of values (see cli/run.py)
    ablation: dict = field(default_factory=dict)

    def iter_slots(self):
        for value in self.slots.values():
            yield from (value if isinstance(value, list) else [value])


@dataclass(frozen=True)
class ResolvedSpec:
    """A spec whose plugins are found and whose params are validated dataclass instances."""

    spec: Spec
    plugins: dict[str, Any]  #: slot key -> (PluginInfo, params) or a list of those for "rewards"

    def build(self, key: str, registry: Registry | None = None):
        """Build the plugin(s) of a slot."""
        registry = registry or get_registry()
        entry = self.plugins[key]
        if isinstance(entry, list):
            return [registry.create(i.kind, i.name, p) for i, p in entry]
        info, params = entry
        return registry.create(info.kind, info.name, params)

    def to_dict(self) -> dict:
        """The resolved spec as plain data, every default filled in, with plugin versions."""
        out: dict[str, Any] = {"name": self.spec.name, "seed": self.spec.seed}
        if self.spec.description:
            out["description"] = self.spec.description

        def one(info, params):
            return {"name": info.name, "params": params_to_dict(params),
                    "distribution": info.distribution, "version": info.version}

        for key, entry in self.plugins.items():
            out[key] = [one(*e) for e in entry] if isinstance(entry, list) else one(*entry)
        for key in _SETTINGS:
            out[key] = params_to_dict(getattr(self.spec, key))
        return out


def _parse_slot(where: str, key: str, kind: str, value: Any) -> Slot:
    if isinstance(value, str):
        return Slot(kind, value, {}, key)
    if not isinstance(value, dict):
        raise SpecError(f"{where}: {key}: expected {{name: ..., params: {{...}}}}, got {type(value).__name__}")
    for k in value:
        if k not in ("name", "params"):
            raise SpecError(f"{where}: {key}.{k}: unknown key{suggest(k, ['name', 'params'])}; a slot has name and params")
    name = value.get("name")
    if not isinstance(name, str) or not name:
        raise SpecError(f"{where}: {key}.name: a plugin name is required")
    params = value.get("params") or {}
    if not isinstance(params, dict):
        raise SpecError(f"{where}: {key}.params: expected a mapping, got {type(params).__name__} [plugin {name}]")
    return Slot(kind, name, dict(params), key)


def parse_spec(raw: Any, where: str = "<spec>") -> Spec:
    """Check a spec's structure and settings (stage 1)."""
    if not isinstance(raw, dict):
        raise SpecError(f"{where}: a spec must be a YAML mapping, got {type(raw).__name__}")
    for k in raw:
        if k not in _TOP:
            raise SpecError(f"{where}: {k}: unknown key{suggest(k, _TOP)}")
    slots: dict[str, Any] = {}
    for key, kind in SLOTS.items():
        if key not in raw or raw[key] is None:
            continue
        if key == "rewards":
            if not isinstance(raw[key], list):
                raise SpecError(f"{where}: rewards: expected a list of {{name, params}} slots")
            items = [_parse_slot(where, f"rewards[{i}]", kind, v) for i, v in enumerate(raw[key])]
            names = [s.name for s in items]
            dup = next((n for n in names if names.count(n) > 1), None)
            if dup:
                raise SpecError(f"{where}: rewards: reward {dup!r} is listed twice")
            slots[key] = items
        else:
            slots[key] = _parse_slot(where, key, kind, raw[key])
    name = raw.get("name", Path(where).stem)
    seed = raw.get("seed", 0)
    if not isinstance(name, str):
        raise SpecError(f"{where}: name: expected str, got {type(name).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise SpecError(f"{where}: seed: expected int, got {type(seed).__name__} {seed!r}")
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise SpecError(f"{where}: description: expected str")
    settings = {k: validate_params(cls, raw.get(k), where=where, key=k) for k, cls in _SETTINGS.items()}
    ablation = raw.get("ablation") or {}
    if not isinstance(ablation, dict) or not all(isinstance(v, list) and v for v in ablation.values()):
        raise SpecError(f"{where}: ablation: expected a mapping of swap key -> non-empty list of values")
    return Spec(where, name, seed, description, slots, raw=raw, ablation=dict(ablation), **settings)


def load_spec(path: str | Path) -> Spec:
    """Read and parse a spec file (stage 1)."""
    path = Path(path)
    if not path.is_file():
        raise SpecError(f"{path}: no such spec file")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise SpecError(f"{path}: malformed YAML{at}: {problem}") from None
    except UnicodeDecodeError:
        raise SpecError(f"{path}: not a text file") from None
    return parse_spec(raw, str(path))


def resolve_spec(spec: Spec, registry: Registry | None = None) -> ResolvedSpec:
    """Look up every plugin and validate its params (stage 2)."""
    registry = registry or get_registry()
    where = spec.path
    plugins: dict[str, Any] = {}

    def one(slot: Slot):
        try:
            info = registry.get(slot.kind, slot.name)
        except RegistryError as e:
            raise SpecError(f"{where}: {slot.key}.name: {e}") from None
        params = validate_params(info.params, slot.params, where=where, key=f"{slot.key}.params", plugin=slot.name)
        return info, params

    for key, value in spec.slots.items():
        plugins[key] = [one(s) for s in value] if isinstance(value, list) else one(value)
    return ResolvedSpec(spec, plugins)


def spec_with_overrides(raw: dict, overrides: dict[str, Any]) -> dict:
    """A deep copy of a raw spec with dotted-path overrides applied (for ablations).

    ``{"tracker": "pybullet-wbc"}`` swaps a slot's plugin (its params reset);
    ``{"training.beta": 5.0}`` sets a setting; ``{"tracker.params.kp": 100}`` a param.
    """
    import copy

    out = copy.deepcopy(raw)
    for path, value in overrides.items():
        parts = path.split(".")
        if len(parts) == 1 and parts[0] in SLOTS and parts[0] != "rewards" and isinstance(value, str):
            out[parts[0]] = {"name": value}
            continue
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise SpecError(f"override {path}: {p} is not a mapping")
        node[parts[-1]] = value
    return out

