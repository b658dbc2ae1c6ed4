"""Seeded standard normal draws for per-pixel sensor noise, cheap enough for every frame.

Drawing 217k normals per 512x424 frame with numpy's ziggurat takes about 2 ms, most of the
depth camera's budget. :class:`NormalSource` draws a bank of ``banks`` frames' worth of
N(0, 1) values once, then serves each frame a window of it at a random offset, with a fresh
random sign per value (the signs come from raw generator bits, which are ~20x cheaper than
normals). Within a frame the values are independent N(0, 1); two frames' windows may overlap
in magnitudes, but the fresh signs leave them uncorrelated.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F32Array = NDArray[np.float32]


class NormalSource:
    """Serves ``n`` N(0, 1) float32 values per :meth:`draw`, seeded by ``seed``."""

    def __init__(self, seed: int, n: int, banks: int = 4) -> None:
        self.n = n
        self._rng = np.random.Generator(np.random.SFC64(seed))
        self._bank: F32Array = self._rng.standard_normal(n * banks, dtype=np.float32)

    def draw(self) -> F32Array:
        """n fresh N(0, 1) float32 values."""
        magnitudes, bits = self.draw_parts()
        bits &= np.uint32(0x80000000)  # a random IEEE sign bit per value
        out = magnitudes.view(np.uint32) ^ bits
        return out.view(np.float32)

    def draw_parts(self) -> tuple[F32Array, NDArray[np.uint32]]:
        """What :meth:`draw` combines, from the same generator calls: the bank's window (n,)
        and n raw 32-bit words whose top bit is each value's sign (set: negative). For a
        consumer that applies the signs in its own pass (the depth camera's cloud kernel)."""
        off = int(self._rng.integers(0, self._bank.shape[0] - self.n + 1))
        bits = self._rng.bit_generator.random_raw((self.n + 1) // 2).view(np.uint32)[: self.n]
        return self._bank[off : off + self.n], bits
