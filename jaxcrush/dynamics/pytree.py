"""Frozen dataclasses registered as JAX pytrees (every field a leaf)."""

from __future__ import annotations

import dataclasses

import jax


def pytree_dataclass(cls):
    """Freeze ``cls`` as a dataclass and register it as a pytree whose leaves are its fields."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    data = [f.name for f in dataclasses.fields(cls)]
    jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=[])
    cls.replace = lambda self, **kw: dataclasses.replace(self, **kw)
    return cls

