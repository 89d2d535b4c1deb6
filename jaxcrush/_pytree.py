"""Frozen dataclasses registered as JAX pytrees (every field a leaf unless marked static)."""

from __future__ import annotations

import dataclasses

import jax


def pytree_dataclass(cls):
    """Freeze ``cls`` as a dataclass and register it as a pytree; fields declared with
    ``static_field()`` are treated as hashable metadata, the rest as leaves."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    data = [f.name for f in fields if not f.metadata.get("static")]
    meta = [f.name for f in fields if f.metadata.get("static")]
    jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)
    cls.replace = lambda self, **kw: dataclasses.replace(self, **kw)
    return cls


def static_field(**kwargs):
    return dataclasses.field(metadata={"static": True}, **kwargs)
