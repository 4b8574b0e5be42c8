"""Named observation layouts: a flat float32 vector made of named, bounded parts.

Policies and tests address observations by part name, never by magic index::

    >>> lay = Layout([Part("features", (2, 2), -1.5, 1.5), Part("visible", (2,), 0.0, 1.0)])
    >>> lay.size
    6
    >>> vec = lay.pack({"features": [[0.1, 0.2], [0.3, 0.4]], "visible": [1, 0]})
    >>> lay.unpack(vec)["visible"].tolist()
    [1.0, 0.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

__all__ = ["Part", "Layout"]


@dataclass(frozen=True)
class Part:
    """One named part: its shape, bounds (values are clipped into them) and meaning."""

    name: str
    shape: tuple[int, ...]
    low: float
    high: float
    doc: str = ""

    @property
    def size(self) -> int:
        return math.prod(self.shape)


class Layout:
    """An ordered set of :class:`Part` s laid out in one flat vector."""

    def __init__(self, parts) -> None:
        self.parts: tuple[Part, ...] = tuple(parts)
        names = [p.name for p in self.parts]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate part names in {names}")
        self.slices: dict[str, slice] = {}
        i = 0
        for p in self.parts:
            self.slices[p.name] = slice(i, i + p.size)
            i += p.size
        self.size = i
        self.low = (
            np.concatenate([np.full(p.size, p.low, np.float32) for p in self.parts])
            if self.parts
            else np.zeros(0, np.float32)
        )
        self.high = (
            np.concatenate([np.full(p.size, p.high, np.float32) for p in self.parts])
            if self.parts
            else np.zeros(0, np.float32)
        )
        self._by_name = {p.name: p for p in self.parts}

    def __contains__(self, name: str) -> bool:
        return name in self._by_name

    def part(self, name: str) -> Part:
        return self._by_name[name]

    def space(self) -> spaces.Box:
        return spaces.Box(self.low.copy(), self.high.copy(), dtype=np.float32)

    def pack(self, values: dict, out: np.ndarray | None = None) -> np.ndarray:
        """Flatten ``values`` (name → array) into a float32 vector, clipped to the bounds."""
        vec = np.empty(self.size, np.float32) if out is None else out
        for p in self.parts:
            vec[self.slices[p.name]] = np.asarray(values[p.name], dtype=np.float64).reshape(-1)
        np.clip(vec, self.low, self.high, out=vec)
        return vec

    def pack_rows(self, values: dict, rows: int) -> np.ndarray:
        """(rows, size) float32 matrix: each value is ``(rows, *shape)`` or one row for all."""
        mat = np.empty((rows, self.size), np.float32)
        for p in self.parts:
            v = np.asarray(values[p.name], dtype=np.float64)
            mat[:, self.slices[p.name]] = (
                v.reshape(rows, -1) if v.size == rows * p.size else v.reshape(-1)
            )
        np.clip(mat, self.low, self.high, out=mat)
        return mat

    def unpack(self, vec) -> dict[str, np.ndarray]:
        """Split a vector (or a batch (..., size)) into its named parts, reshaped."""
        v = np.asarray(vec)
        lead = v.shape[:-1]
        return {p.name: v[..., self.slices[p.name]].reshape(lead + p.shape) for p in self.parts}

    def describe(self) -> str:
        """A markdown table of the layout (used in the docs)."""
        rows = ["| slice | part | shape | range | meaning |", "|---|---|---|---|---|"]
        for p in self.parts:
            s = self.slices[p.name]
            rows.append(
                f"| {s.start}:{s.stop} | `{p.name}` | {p.shape} | [{p.low}, {p.high}] | {p.doc} |"
            )
        return "\n".join(rows)
