"""Bollard types: the dataset's lab bollard and common quay bollards, each a mesh a site picks by name.

``[perception.bollard] type = "tee"`` (see :class:`perception.config.BollardConfig`) loads
``data/bollards/tee.obj``; the default ``"tb50"`` is the dataset's TMS-SGI-TB50 CAD mesh at the path of
``mesh``. The generated meshes are full size in millimetres (``scale = 1.0``); the lab's TB50 replica is
0.62x its CAD. :mod:`perception.bollards.shapes` builds them from catalogue dimensions (sources there),
``scripts/make_bollards.py`` writes them.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import cast, get_args

from configkit.resources import resolve
from perception.config import BollardConfig, BollardType
from perception.errors import ModelError

DATASET_TYPE = "tb50"  # the dataset's bollard: the mesh named by ``BollardConfig.mesh``
GENERATED_DIR = "data/bollards"  # the bundled folder (configkit.resources resolves it, checkout or installed)
BOLLARD_TYPES: tuple[str, ...] = get_args(BollardType)  # the config's choices
GENERATED_TYPES = tuple(k for k in BOLLARD_TYPES if k != DATASET_TYPE)  # data/bollards/<type>.obj
NATURAL_SCALE = {DATASET_TYPE: 0.62}  # real size / mesh size when a type is used as is (lab replica); else 1.0


def mesh_path(config: BollardConfig) -> Path:
    """The mesh file of the configured bollard type; ``ModelError`` for an unknown type, or for a
    generated type combined with a ``mesh`` other than the default (which of the two was meant?)."""
    kind = getattr(config, "type", DATASET_TYPE)
    if kind == DATASET_TYPE:
        return resolve(config.mesh)
    if kind not in GENERATED_TYPES:
        raise ModelError(f"bollard type {kind!r} is unknown; the types are {', '.join(BOLLARD_TYPES)}")
    if config.mesh != BollardConfig.mesh:
        raise ModelError(
            f"bollard type {kind!r} has its own mesh, but mesh = {config.mesh!r} is also set; "
            f"use type = {DATASET_TYPE!r} with a mesh of your own"
        )
    return resolve(f"{GENERATED_DIR}/{kind}.obj")


def type_config(kind: str, base: BollardConfig | None = None) -> BollardConfig:
    """The bollard config of type ``kind`` at its natural scale (the lab replica's 0.62 for ``tb50``, full
    size for the generated ones), other settings from ``base`` (default: the defaults)."""
    if kind not in BOLLARD_TYPES:
        raise ModelError(f"bollard type {kind!r} is unknown; the types are {', '.join(BOLLARD_TYPES)}")
    base = base or BollardConfig()
    return dataclasses.replace(
        base, type=cast(BollardType, kind), scale=NATURAL_SCALE.get(kind, 1.0), mesh_unit_m=0.001, mesh_up_axis="y"
    )
