"""Dataclasses of arrays holding one row per item (elements, texels): their length, concatenation and rows."""
from __future__ import annotations

from dataclasses import fields
from typing import Self

import numpy as np


class Rows:
    """A base for a dataclass whose every field is an array with one row per item."""

    def __len__(self) -> int:
        return len(getattr(self, fields(self)[0].name))

    @classmethod
    def concatenate(cls, parts: list[Self]) -> Self:
        return cls(**{field.name: np.concatenate([getattr(p, field.name) for p in parts]) for field in fields(cls)})

    def select(self, rows: np.ndarray | slice) -> Self:
        """The items at `rows` (indices, a mask or a slice)."""
        return type(self)(**{field.name: getattr(self, field.name)[rows] for field in fields(self)})
