"""viploco.enum_fields.coerce_enum: string values of enum fields become members."""

from __future__ import annotations

import dataclasses
import enum

import pytest

from viploco.enum_fields import coerce_enum


class Colour(enum.Enum):
    RED = "red"
    BLUE = "blue"


@dataclasses.dataclass(frozen=True)
class Paint:
    colour: Colour = Colour.RED

    def __post_init__(self) -> None:
        coerce_enum(self, "colour", Colour)


def test_string_becomes_member_and_member_stays() -> None:
    assert Paint("blue").colour is Colour.BLUE
    assert Paint(Colour.RED).colour is Colour.RED


def test_unknown_value_names_field_and_choices() -> None:
    with pytest.raises(ValueError, match=r"Paint\.colour='green' is unknown; use one of "
                                         r"\['red', 'blue'\]\."):
        Paint("green")
