"""The classifier's classes (fdid.classes): the default list and its order, names, bitmasks,
motor positions and the classes of flight labels."""

import pytest

from fdid.classes import DEFAULT_CLASSES, FaultClass, class_of_label, parse_class


def test_twenty_default_classes_in_order():
    assert len(DEFAULT_CLASSES) == 20
    assert len(set(DEFAULT_CLASSES)) == 20
    assert [c.name for c in DEFAULT_CLASSES] == [
        "none",
        "M1", "M2", "M3", "M4",
        "M1+2", "M1+3", "M1+4", "M2+3", "M2+4", "M3+4",
        "M1+2+3", "M1+2+4", "M1+3+4", "M2+3+4",
        "M1+2+3+4",
        "P1", "P2", "P3", "P4",
    ]  # fmt: skip
    assert DEFAULT_CLASSES[0] == FaultClass("none")
    assert all(c.kind == "prop_loss" for c in DEFAULT_CLASSES[1:16])
    assert [c.motors for c in DEFAULT_CLASSES[16:]] == [(1,), (2,), (3,), (4,)]
    assert all(c.kind == "partial" for c in DEFAULT_CLASSES[16:])


def test_name_parse_round_trip():
    for c in DEFAULT_CLASSES:
        assert parse_class(c.name) == c
    assert parse_class("M1+3") == FaultClass("prop_loss", (1, 3))
    assert parse_class("P2") == FaultClass("partial", (2,))


@pytest.mark.parametrize(
    "name", ["", "X1", "M", "P", "M5", "M0", "M1+", "M+1", "Ma", "none2", "NONE", "M1+1", "M3+1"]
)
def test_parse_rejects_bad_names(name):
    with pytest.raises(ValueError):
        parse_class(name)


def test_bitmask_motor_n_is_bit_n_minus_1():
    assert FaultClass("none").bitmask == 0
    assert parse_class("M1").bitmask == 0b0001
    assert parse_class("M4").bitmask == 0b1000
    assert parse_class("M1+3").bitmask == 0b0101
    assert parse_class("M2+3+4").bitmask == 0b1110
    assert parse_class("M1+2+3+4").bitmask == 0b1111
    assert parse_class("P3").bitmask == 0b0100
    # the 15 propeller-loss classes have the 15 distinct non-zero masks
    masks = sorted(c.bitmask for c in DEFAULT_CLASSES if c.kind == "prop_loss")
    assert masks == list(range(1, 16))


def test_positions_text():
    assert parse_class("M1+3").positions == "FR,FL"
    assert parse_class("M2+4").positions == "RL,RR"
    assert parse_class("M1+2+3+4").positions == "FR,RL,FL,RR"
    assert FaultClass("none").positions == ""


def test_class_of_label():
    assert class_of_label({"kind": "none", "motors": []}) == FaultClass("none")
    assert class_of_label({}) == FaultClass("none")
    assert class_of_label({"kind": "prop_loss", "motors": [3, 1]}) == parse_class("M1+3")
    assert class_of_label({"kind": "prop_loss", "motors": [2]}) == parse_class("M2")
    assert class_of_label({"kind": "partial", "motors": [4], "thrust_factor": 0.5}) == (
        parse_class("P4")
    )
    label = {"kind": "prop_loss", "motors": [1, 2, 3, 4], "label": "M1+2+3+4"}
    assert class_of_label(label).name == label["label"]
