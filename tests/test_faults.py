"""Propeller-fault parsing and the 15 propeller-loss classes (firmware_sim.faults)."""

import pytest

from firmware_sim.errors import ConfigError
from firmware_sim.faults import (
    MOTOR_NAMES,
    PROP_LOSS_CLASSES,
    FaultSpec,
    parse_motor_set,
    parse_partial,
    parse_prop_loss,
)


@pytest.mark.parametrize(
    ("text", "motors"),
    [
        ("1", (1,)),
        ("4", (4,)),
        ("1+3", (1, 3)),
        ("3+1", (1, 3)),
        ("4+2+1", (1, 2, 4)),
        ("1+2+3+4", (1, 2, 3, 4)),
        (" 2 + 3 ", (2, 3)),
    ],
)
def test_prop_loss_parses_and_sorts(text, motors):
    spec = parse_prop_loss(text, onset_s=5.0)
    assert spec.kind == "prop_loss"
    assert spec.motors == motors
    assert spec.thrust_factor == 0.0
    assert spec.onset_s == 5.0


def test_prop_loss_onset_defaults_to_random():
    assert parse_prop_loss("2").onset_s is None


@pytest.mark.parametrize("text", ["0", "5", "1+1", "3+1+3", "x", "", "1+", "+", "-1", "1.5"])
def test_prop_loss_rejects(text):
    with pytest.raises(ConfigError):
        parse_prop_loss(text)


def test_config_error_is_a_value_error():
    """Callers that catch ValueError (argparse types, generic code) still see it."""
    with pytest.raises(ValueError):
        parse_motor_set("9")


def test_partial_parses():
    spec = parse_partial("2:0.5", onset_s=7.5)
    assert spec == FaultSpec("partial", (2,), 0.5, 7.5)
    assert spec.label == "M2@0.50"


@pytest.mark.parametrize(
    "text", ["2", "2:1.5", "2:1", "2:0", "2:-0.5", "1+2:0.5", "2:abc", "5:0.5", ":0.5", "2:", ""]
)
def test_partial_rejects(text):
    with pytest.raises(ConfigError):
        parse_partial(text)


def test_fifteen_prop_loss_classes():
    classes = PROP_LOSS_CLASSES
    assert len(classes) == 15
    assert len(set(classes)) == 15
    for c in classes:
        assert len(c) >= 1
        assert len(set(c)) == len(c)
        assert tuple(sorted(c)) == c
        assert set(c) <= {1, 2, 3, 4}
    # every non-empty subset of the four motors is there
    subsets = {tuple(m for m in (1, 2, 3, 4) if mask >> (m - 1) & 1) for mask in range(1, 16)}
    assert set(classes) == subsets
    # ordered by size, then lexicographically (the classifier's class index depends on it)
    assert list(classes) == sorted(classes, key=lambda c: (len(c), c))
    assert classes[0] == (1,) and classes[-1] == (1, 2, 3, 4)


def test_motor_names_are_quad_x():
    assert MOTOR_NAMES == {1: "FR", 2: "RL", 3: "FL", 4: "RR"}


@pytest.mark.parametrize("motors", PROP_LOSS_CLASSES)
def test_every_class_round_trips_through_its_text(motors):
    text = "+".join(str(m) for m in motors)
    spec = parse_prop_loss(text)
    assert spec.motors == motors
    assert spec.label == "M" + text


def test_health():
    assert FaultSpec().health() == [1.0, 1.0, 1.0, 1.0]
    assert parse_prop_loss("1+3").health() == [0.0, 1.0, 0.0, 1.0]
    assert parse_prop_loss("1+2+3+4").health() == [0.0, 0.0, 0.0, 0.0]
    assert parse_prop_loss("4").health() == [1.0, 1.0, 1.0, 0.0]
    assert parse_partial("2:0.5").health() == [1.0, 0.5, 1.0, 1.0]
    assert parse_partial("4:0.25").health() == [1.0, 1.0, 1.0, 0.25]


def test_health_returns_a_fresh_list():
    spec = parse_prop_loss("1")
    h = spec.health()
    h[0] = 1.0
    assert spec.health() == [0.0, 1.0, 1.0, 1.0]


def test_labels():
    assert FaultSpec().label == "none"
    assert parse_prop_loss("3+1").label == "M1+3"
    assert parse_prop_loss("1+2+3+4").label == "M1+2+3+4"
