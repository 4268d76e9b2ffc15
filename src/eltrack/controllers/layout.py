"""Named blocks laid end to end in one float64 vector: a kernel's parameters, state, scratch.

One :class:`Layout` per vector serves its three readers: the builder packs the vector with
it, the compiled kernel reads its offsets as compile-time constants
(:meth:`Layout.constants`, bound by :func:`eltrack._jit.specialize.specialize`), and results
unpack it by block name.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["Layout"]


class Layout:
    """Blocks ``(name, shape)`` in order; a scalar block has the shape ``()``.

    Parameters
    ----------
    blocks : sequence of (str, tuple of int)
        Each block's name and shape (row-major within the vector).
    """

    def __init__(self, blocks: Sequence[tuple[str, tuple[int, ...]]]) -> None:
        self.shapes: dict[str, tuple[int, ...]] = {}
        self.offsets: dict[str, int] = {}
        offset = 0
        for name, shape in blocks:
            if name in self.shapes:
                raise ValueError(f"layout: block {name!r} given twice")
            shape = tuple(int(s) for s in shape)
            self.shapes[name] = shape
            self.offsets[name] = offset
            offset += int(np.prod(shape, dtype=np.int64))
        self.size = offset

    def __repr__(self) -> str:
        return f"Layout({list(self.shapes.items())!r})"

    def block_size(self, name: str) -> int:
        """Number of entries of block ``name``."""
        return int(np.prod(self.shapes[name], dtype=np.int64))

    def slice(self, name: str) -> slice:
        """Where block ``name`` lies in the vector."""
        start = self.offsets[name]
        return slice(start, start + self.block_size(name))

    def pack(self, values: Mapping[str, Any]) -> np.ndarray:
        """The vector holding ``values[name]`` in each block (every block given).

        Raises
        ------
        ValueError
            A block missing, an unknown name, or a value whose size is not its block's.
        """
        missing = [name for name in self.shapes if name not in values]
        unknown = [name for name in values if name not in self.shapes]
        if missing or unknown:
            raise ValueError(f"layout: missing blocks {missing}, unknown blocks {unknown}")
        out = np.empty(self.size)
        for name in self.shapes:
            value = np.asarray(values[name], dtype=np.float64).ravel()
            if value.size != self.block_size(name):
                raise ValueError(
                    f"layout: block {name!r} needs {self.block_size(name)} entries, "
                    f"got {value.size}"
                )
            out[self.slice(name)] = value
        return out

    def unpack(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """Split a vector ``(size,)`` or rows of vectors ``(rows, size)`` into named blocks,
        shaped ``shape`` or ``(rows, *shape)`` (views, not copies)."""
        rows = np.asarray(rows)
        lead = rows.shape[:-1]
        return {
            name: rows[..., self.slice(name)].reshape(lead + shape)
            for name, shape in self.shapes.items()
        }

    def constants(self, prefix: str) -> dict[str, int]:
        """Each block's offset as ``{prefix + NAME: offset}`` (names upper-cased), and the
        vector's length as ``prefix + "SIZE"``: the globals a kernel template reads."""
        out = {f"{prefix}{name.upper()}": offset for name, offset in self.offsets.items()}
        out[f"{prefix}SIZE"] = self.size
        return out
