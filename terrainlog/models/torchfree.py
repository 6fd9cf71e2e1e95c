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


def _to_numpy(obj: Any, seen: dict[int, Any]) -> Any:
    import torch

    if id(obj) in seen:
        return seen[id(obj)]
    if isinstance(obj, torch.Tensor):
        out: Any = TensorArray(obj.detach().cpu().numpy().copy())
    elif isinstance(obj, torch.nn.Module):
        out = _module_state(obj, seen)
    elif isinstance(obj, list):
        out = [_to_numpy(v, seen) for v in obj]
    elif isinstance(obj, tuple):
        out = tuple(_to_numpy(v, seen) for v in obj)
    elif isinstance(obj, dict):
        out = {k: _to_numpy(v, seen) for k, v in obj.items()}
    elif _walked(obj):
        seen[id(obj)] = obj
        for key, value in list(vars(obj).items()):
            setattr(obj, key, _to_numpy(value, seen))
        out = obj
    else:
        out = obj
    seen[id(obj)] = out
    return out


def _module_state(module: Any, seen: dict[int, Any]) -> ModuleState:
    kinds = {cls: kind for kind, cls in _module_classes().items()}
    kind = kinds.get(type(module))
    if kind is None:
        raise TypeError(f"cannot persist the torch module {type(module).__qualname__}")
    if any(len(getattr(module, k)) for k in ("_parameters", "_buffers", "_modules")):
        raise TypeError(f"cannot persist {type(module).__qualname__}: it registers tensors")
    internals = _module_internals()
    attrs = {k: _to_numpy(v, seen) for k, v in vars(module).items() if k not in internals}
    return ModuleState(kind, attrs)


def _to_torch(obj: Any, seen: dict[int, Any]) -> Any:
    import torch

    if id(obj) in seen:
        return seen[id(obj)]
    if isinstance(obj, TensorArray):
        out: Any = torch.from_numpy(np.array(obj.values))
    elif isinstance(obj, ModuleState):
        cls = _module_classes()[obj.kind]
        out = object.__new__(cls)
        torch.nn.Module.__init__(out)
        for key, value in obj.attrs.items():
            setattr(out, key, _to_torch(value, seen))
    elif isinstance(obj, list):
        out = [_to_torch(v, seen) for v in obj]
    elif isinstance(obj, tuple):
        out = tuple(_to_torch(v, seen) for v in obj)
    elif isinstance(obj, dict):
        out = {k: _to_torch(v, seen) for k, v in obj.items()}
    elif _walked(obj):
        seen[id(obj)] = obj
        for key, value in list(vars(obj).items()):
            setattr(obj, key, _to_torch(value, seen))
        out = obj
    else:
        out = obj
    seen[id(obj)] = out
    return out


def torch_free(model: Any) -> Any:
    """A copy of `model` with its torch tensors and allowed modules as numpy records."""
    return _to_numpy(copy.deepcopy(model), {})


def with_torch(model: Any) -> Any:
    """`model` (a `torch_free` copy) with its tensors and modules rebuilt, in place."""
    return _to_torch(model, {})
