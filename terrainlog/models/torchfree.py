"""Fitted aeon models without torch objects in them, so that skops can persist them.

aeon's QUANT keeps its intervals as torch tensors and Hydra keeps its kernels in a torch
`nn.Module`; skops cannot write either. `torch_free` returns a copy of a fitted model in
which every tensor is a `TensorArray` (a numpy array) and every allowed module a
`ModuleState` (its plain attributes), and `with_torch` turns such a copy back. Only the
module classes named in `_module_classes` are rebuilt, and only aeon and scikit-learn
objects are walked into; anything else is left as it is (and skops then refuses it unless
trusted). The rocket pipelines call these from `__getstate__` and `__setstate__`.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["ModuleState", "TensorArray", "torch_free", "with_torch"]

_WALKED = ("aeon.", "sklearn.")


@dataclass
class TensorArray:
    """A torch tensor's values, as numpy (dtype kept)."""

    values: npt.NDArray[Any]


@dataclass
class ModuleState:
    """The plain attributes of a torch module of an allowed class, named by `kind`."""

    kind: str
    attrs: dict[str, Any]


def _module_classes() -> dict[str, type]:
    from aeon.transformations.collection.convolution_based._hydra import (  # type: ignore[import-untyped,unused-ignore]
        _HydraInternal,
    )

    return {"aeon.hydra": _HydraInternal}


def _walked(obj: object) -> bool:
    return type(obj).__module__.startswith(_WALKED) and hasattr(obj, "__dict__")


def _module_internals() -> set[str]:
    import torch

    return set(vars(torch.nn.Module()))


_NOT_A_LEAF = object()  # what a leaf converter returns for an object it leaves to the walk
Leaf = Callable[[Any, dict[int, Any]], Any]


def _walk(obj: Any, seen: dict[int, Any], leaf: Leaf) -> Any:
    """`obj` with `leaf`'s conversion applied to every leaf it reaches: lists, tuples,
    dicts and the aeon and scikit-learn objects are walked into (objects in place), each
    object converted once however often it is referred to (`seen`)."""
    if id(obj) in seen:
        return seen[id(obj)]
    out = leaf(obj, seen)
    if out is _NOT_A_LEAF:
        out = _walk_into(obj, seen, leaf)
    seen[id(obj)] = out
    return out


def _walk_into(obj: Any, seen: dict[int, Any], leaf: Leaf) -> Any:
    if isinstance(obj, list):
        return [_walk(v, seen, leaf) for v in obj]
    if isinstance(obj, tuple):
        return tuple(_walk(v, seen, leaf) for v in obj)
    if isinstance(obj, dict):
        return {k: _walk(v, seen, leaf) for k, v in obj.items()}
    if _walked(obj):
        seen[id(obj)] = obj
        for key, value in list(vars(obj).items()):
            setattr(obj, key, _walk(value, seen, leaf))
    return obj


def _numpy_leaf(obj: Any, seen: dict[int, Any]) -> Any:
    import torch

    if isinstance(obj, torch.Tensor):
        return TensorArray(obj.detach().cpu().numpy().copy())
    if isinstance(obj, torch.nn.Module):
        return _module_state(obj, seen)
    return _NOT_A_LEAF


def _module_state(module: Any, seen: dict[int, Any]) -> ModuleState:
    kinds = {cls: kind for kind, cls in _module_classes().items()}
    kind = kinds.get(type(module))
    if kind is None:
        raise TypeError(f"cannot persist the torch module {type(module).__qualname__}")
    if any(len(getattr(module, k)) for k in ("_parameters", "_buffers", "_modules")):
        raise TypeError(f"cannot persist {type(module).__qualname__}: it registers tensors")
    internals = _module_internals()
    attrs = {k: _walk(v, seen, _numpy_leaf) for k, v in vars(module).items() if k not in internals}
    return ModuleState(kind, attrs)


def _torch_leaf(obj: Any, seen: dict[int, Any]) -> Any:
    import torch

    if isinstance(obj, TensorArray):
        return torch.from_numpy(np.array(obj.values))
    if isinstance(obj, ModuleState):
        out: Any = object.__new__(_module_classes()[obj.kind])
        torch.nn.Module.__init__(out)
        for key, value in obj.attrs.items():
            setattr(out, key, _walk(value, seen, _torch_leaf))
        return out
    return _NOT_A_LEAF


def torch_free(model: Any) -> Any:
    """A copy of `model` with its torch tensors and allowed modules as numpy records."""
    return _walk(copy.deepcopy(model), {}, _numpy_leaf)


def with_torch(model: Any) -> Any:
    """`model` (a `torch_free` copy) with its tensors and modules rebuilt, in place."""
    return _walk(model, {}, _torch_leaf)
