"""Enum-valued fields of the frozen config dataclasses.

Configs read back from JSON (saved runs, bundles) or built by hand may hold an enum field as
its string value; ``__post_init__`` turns it into the member, or fails with a message that
names the field and the accepted values.
"""

from __future__ import annotations

import enum
from typing import Any


def coerce_enum(config: Any, field: str, enum_type: type[enum.Enum]) -> None:
    """Set ``config.field`` (a frozen dataclass's) to ``enum_type(value)`` when it is a string.

    Raises:
      ValueError: the string is no value of ``enum_type`` (the message lists the values).
    """
    value = getattr(config, field)
    if not isinstance(value, str):
        return
    try:
        object.__setattr__(config, field, enum_type(value))
    except ValueError as err:
        raise ValueError(f"{type(config).__name__}.{field}={value!r} is unknown; use one of "
                         f"{[m.value for m in enum_type]}.") from err
