"""The training recipe: one dataclass tree with defaults in code, overridable from a YAML file.
The checkpoint and the exported bundle carry the recipe that made them."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from fdid.decision import DecisionConfig
from fdid.errors import ConfigError
from fdid.learn.models import AutoEncConfig, ConvFront, DclnnConfig
from fdid.yamlconf import load_yaml


@dataclass(frozen=True)
class DataConfig:
    rate_hz: float = 100.0
    window: int = 25
    stride: int = 2  # samples between windows in the daemon (20 ms at 100 Hz)
    channels: tuple[str, ...] = ("accel", "gyro")
    source: str = "auto"
    val_fraction: float = 0.15
    detector_stride: int = 4  # subsampling of normal windows for autoencoder training
    max_normal_windows: int = 60000
    classify_after_s: float = 0.6  # classifier windows end within this long after onset
    classify_from_s: float = 0.02  # ... and no sooner (they hold almost no fault before)
    partial_max_factor: float = 0.7  # partial losses milder than this are not a class example
    none_share: float = 0.5  # share of "no fault" windows in the classifier's training set
    none_weight: float = 0.5  # share of the classifier's loss weight on "no fault"
    classify_stride: int = 1  # samples between a faulty flight's classifier windows
    # fault windows ending within early_s of onset are repeated early_repeats more times (the
    # first 150 ms decide the delay); off by default: docs/learning_experiments.md §9
    early_s: float = 0.15
    early_repeats: int = 0
    # the motor outputs taken relative to their level in each window (fdid.windows
    # .relative_to_window): a vehicle's hover command is its own; docs/learning_experiments.md §27
    outputs_relative: bool = False


@dataclass(frozen=True)
class HardNegativeConfig:
    """After the classifier's first fit: the training normal windows it finds most fault-like
    join its training set (``repeats`` times) as "no fault", and it trains on for ``epochs``.
    The false-alarm rate is set by these rare windows, which random sampling almost never draws."""

    count: int = 1000  # 0: off (see docs/learning_experiments.md)
    rounds: int = 1  # mine and train on again: each round adds the new most fault-like windows
    repeats: int = 3
    stride: int = 2  # stride of the normal windows searched
    epochs: int = 3
    lr: float = 5e-4


@dataclass(frozen=True)
class OptimConfig:
    epochs: int = 12
    batch: int = 256
    lr: float = 2e-3
    weight_decay: float = 1e-5
    patience: int = 4


@dataclass(frozen=True)
class NamerConfig:
    """The partial-loss namer: a DCLNN of the classifier's sizes with four outputs, the motor,
    trained on the windows after onset of partial losses (no milder than
    ``data.partial_max_factor``) and, with ``singles``, of single-motor propeller losses. The
    daemon consults it only when it names a partial loss, over the first windows of the evidence
    run (``decision.partial_span_s``); docs/learning_experiments.md §13."""

    enabled: bool = True
    after_s: float = 1.0  # its windows end from onset + 20 ms to onset + this
    singles: bool = True
    min_windows: int = 200  # fewer training windows than this: no namer (with a warning)
    # validation accuracy peaks within a few epochs, then it overfits: stop two epochs after
    optim: OptimConfig = field(default_factory=lambda: OptimConfig(epochs=15, patience=2))


@dataclass(frozen=True)
class DistilConfig:
    """Distillation (``fdid train --teacher BUNDLE``): the classifier learns the teacher bundle's
    probabilities beside the labels, on the same windows. The teacher is typically an average of
    several classifiers (``fdid average``), whose accuracy one network of the same size would
    keep at a third of the cost (docs/learning_experiments.md §23: on dev it did not). Per
    window the loss is
    ``(1 - weight) * CE(label) + weight * T² * CE(teacher's softmax at T, student's at T)``, each
    weighted by the label's class weight, as without a teacher."""

    weight: float = 0.7  # share of the teacher's targets in the classifier's loss
    temperature: float = 1.0


@dataclass(frozen=True)
class TrainConfig:
    seed: int = 0  # the flights' split, the windows drawn, and (unless torch_seed) the networks
    # the networks' initialisation, dropout and batch order alone (None: seed): a second
    # classifier on the same split and normalisation, to average with the first
    # (docs/learning_experiments.md §21)
    torch_seed: int | None = None
    threads: int = 2
    data: DataConfig = field(default_factory=DataConfig)
    autoenc: AutoEncConfig = field(default_factory=AutoEncConfig)
    dclnn: DclnnConfig = field(default_factory=lambda: DclnnConfig(lstm_units=64))
    optim_autoenc: OptimConfig = field(default_factory=OptimConfig)
    optim_dclnn: OptimConfig = field(default_factory=lambda: OptimConfig(epochs=15))
    hard_negatives: HardNegativeConfig = field(default_factory=HardNegativeConfig)
    namer: NamerConfig = field(default_factory=NamerConfig)
    distil: DistilConfig = field(default_factory=DistilConfig)
    decision: DecisionConfig = field(default_factory=DecisionConfig)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @property
    def net_seed(self) -> int:
        """The seed of the networks' initialisation and batch order."""
        return self.seed if self.torch_seed is None else self.torch_seed


def from_dict(cls: type, data: dict[str, Any], where: str = "") -> Any:
    """Build dataclass ``cls`` from a mapping; unknown keys and wrong types are ConfigErrors."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where or 'config'}: expected a mapping")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs: dict[str, Any] = {}
    defaults = cls()
    for key, value in data.items():
        name = f"{where}.{key}" if where else key
        if key not in fields:
            raise ConfigError(f"unknown config key {name!r}")
        current = getattr(defaults, key)
        if dataclasses.is_dataclass(current):
            kwargs[key] = from_dict(type(current), value, name)
        elif current is None:  # an optional number: torch_seed (int), revise_confidence (float)
            real = "float" in str(fields[key].type)
            kinds = (int, float) if real else (int,)
            if value is not None and (isinstance(value, bool) or not isinstance(value, kinds)):
                what = "a number" if real else "an integer"
                raise ConfigError(f"config key {name!r}: expected {what} or null")
            kwargs[key] = float(value) if real and value is not None else value
        elif isinstance(current, tuple):
            if not isinstance(value, list | tuple):
                raise ConfigError(f"config key {name!r}: expected a list")
            kwargs[key] = tuple(value)
        elif isinstance(current, bool) or isinstance(value, bool):
            if not isinstance(value, bool) or not isinstance(current, bool):
                raise ConfigError(f"config key {name!r}: expected {type(current).__name__}")
            kwargs[key] = value
        elif isinstance(current, int | float) and isinstance(value, int | float):
            if isinstance(current, int) and not isinstance(value, int):
                raise ConfigError(f"config key {name!r}: expected an integer")
            kwargs[key] = type(current)(value)
        elif isinstance(current, str) and isinstance(value, str):
            kwargs[key] = value
        else:
            raise ConfigError(f"config key {name!r}: expected {type(current).__name__}")
    return cls(**kwargs)


def load_config(path: str | Path | None) -> TrainConfig:
    """Defaults, overridden by a YAML file when given; model shapes follow the data config."""
    cfg = TrainConfig()
    if path is not None:
        try:
            raw = load_yaml(Path(path).read_text()) or {}
        except OSError as e:
            raise ConfigError(f"{path}: cannot read ({e.strerror})") from None
        except yaml.YAMLError as e:
            raise ConfigError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
        cfg = from_dict(TrainConfig, raw)
    return consistent(cfg)


def consistent(cfg: TrainConfig) -> TrainConfig:
    """Make the networks' input shapes agree with the data config."""
    from fdid.windows import channel_indices

    try:
        n_ch = len(channel_indices(cfg.data.channels))
    except ValueError as e:
        raise ConfigError(f"data.channels: {e}") from None
    if cfg.data.window < 8 or cfg.data.stride < 1 or cfg.data.classify_stride < 1:
        raise ConfigError("data.window must be ≥ 8, data.stride and data.classify_stride ≥ 1")
    if not 0 <= cfg.data.classify_from_s < cfg.data.classify_after_s:
        raise ConfigError("data.classify_from_s must be in [0, classify_after_s)")
    if cfg.data.outputs_relative and "outputs" not in cfg.data.channels:
        raise ConfigError("data.outputs_relative needs the outputs among data.channels")
    if cfg.decision.thrust_trigger and "outputs" not in cfg.data.channels:
        raise ConfigError(
            "decision.thrust_trigger reads the commands as they are: put outputs among "
            "data.channels"
        )
    if cfg.data.early_repeats < 0 or cfg.data.early_s < 0:
        raise ConfigError("data.early_repeats and data.early_s must be ≥ 0")
    hn = cfg.hard_negatives
    if hn.count < 0 or hn.repeats < 1 or hn.stride < 1 or hn.epochs < 0 or hn.rounds < 1:
        raise ConfigError(
            "hard_negatives: need count ≥ 0, rounds ≥ 1, repeats ≥ 1, stride ≥ 1, epochs ≥ 0"
        )
    if not cfg.namer.after_s > 0 or cfg.namer.min_windows < 1:
        raise ConfigError("namer: need after_s > 0 and min_windows ≥ 1")
    if not 0 <= cfg.distil.weight <= 1 or not cfg.distil.temperature > 0:
        raise ConfigError("distil: need 0 ≤ weight ≤ 1 and temperature > 0")
    if not 0 < cfg.data.rate_hz <= 1000:
        raise ConfigError("data.rate_hz must be in (0, 1000]")
    if not 1 <= cfg.decision.debounce_n <= cfg.decision.debounce_m:
        raise ConfigError("decision: need 1 ≤ debounce_n ≤ debounce_m")
    if cfg.decision.detector_every < 1:
        raise ConfigError("decision.detector_every must be ≥ 1")
    if not 0 < cfg.autoenc.tail <= cfg.data.window:
        raise ConfigError("autoenc.tail must be in 1..window")
    return dataclasses.replace(
        cfg,
        autoenc=dataclasses.replace(cfg.autoenc, channels=n_ch, window=cfg.data.window),
        dclnn=dataclasses.replace(cfg.dclnn, channels=n_ch, window=cfg.data.window),
    )


__all__ = [
    "ConvFront",
    "DataConfig",
    "DecisionConfig",
    "DistilConfig",
    "HardNegativeConfig",
    "NamerConfig",
    "OptimConfig",
    "TrainConfig",
    "load_config",
]
