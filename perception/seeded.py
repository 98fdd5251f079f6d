"""The per-frame path's random generators: ``np.random.default_rng(seed)``'s stream, made cheaply.

``default_rng(seed)`` hashes the seed into a ``SeedSequence`` on every call (about 40 us here, three
times a frame); the sequence depends on the seed alone, so it is made once per seed and each frame's
generator starts from it: the same numbers as ``default_rng(seed)``, a fresh generator each call.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


@lru_cache(maxsize=64)
def _sequence(seed: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(seed)


def generator(seed: int) -> np.random.Generator:
    """A new generator drawing what ``np.random.default_rng(seed)`` draws (``seed`` a non-negative int)."""
    return np.random.Generator(np.random.PCG64(_sequence(int(seed))))
