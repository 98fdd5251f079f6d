"""The per-frame path's random generators: ``np.random.default_rng(seed)``'s stream, made cheaply.

``default_rng(seed)`` hashes the seed into a ``SeedSequence`` and draws the bit generator's starting state
from it on every call (about 10 us warm, several times that in a frame's cold cache, three or four times
a frame). Both depend on the seed alone, so the state words are drawn once per seed (:class:`_SeedState`)
and each frame's generator starts from them: the same numbers as ``default_rng(seed)``, a fresh generator
each call.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray


class _SeedState(np.random.SeedSequence):
    """``SeedSequence(seed)``, its drawn state words kept (read-only) for the next generator."""

    def __init__(self, seed: int) -> None:
        super().__init__(seed)
        self._words: dict[tuple[int, str], NDArray[np.uint32 | np.uint64]] = {}

    def generate_state(self, n_words: int, dtype: Any = np.uint32) -> NDArray[np.uint32 | np.uint64]:
        key = (int(n_words), np.dtype(dtype).str)
        if key not in self._words:
            words = super().generate_state(n_words, dtype)
            words.setflags(write=False)
            self._words[key] = words
        return self._words[key]


@lru_cache(maxsize=64)
def _state(seed: int) -> _SeedState:
    return _SeedState(seed)


def generator(seed: int) -> np.random.Generator:
    """A new generator drawing what ``np.random.default_rng(seed)`` draws (``seed`` a non-negative int)."""
    return np.random.Generator(np.random.PCG64(_state(int(seed))))
