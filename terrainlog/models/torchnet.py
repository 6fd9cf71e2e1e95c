"""Shared torch helpers of terrainlog's networks: device, seeding, inner split, training loop
with early stopping, and the plain state a fitted network is saved as.

Only the torch pipelines import this module (the registry builds them lazily), so importing
`terrainlog.models.registry` never loads torch.

- `pick_device("auto")`: CUDA when present, else CPU. Results on a GPU equal the CPU's up
  to numerics; nothing depends on one.
- `seeded(seed)`: torch's global generator forked and seeded, deterministic algorithms on;
  the caller's random state is left as it was.
- `inner_split(codes, groups, fraction, seed)`: a validation part grouped by run (no run on
  both sides) that holds every class where the runs allow it; segments split at random,
  stratified, without groups.
- `train_network(...)`: Adam(W) over shuffled mini-batches, the validation loss after each
  epoch, the best epoch's weights kept, stopped after `patience` epochs without a better
  loss; returns the training curves (loss and accuracy per epoch, the epoch kept).
- `NetworkModel`: the fitted part of a pipeline (networks plus arrays such as channel means),
  with `payload()` / `restore()` giving and taking plain JSON and numpy arrays: what
  `terrainlog.models.persist` writes as safetensors + JSON.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from terrainlog.features.segments import F64

__all__ = [
    "Augment",
    "Batch",
    "Curves",
    "NetworkModel",
    "TrainSettings",
    "channel_stats",
    "inner_split",
    "one_thread",
    "pick_device",
    "resample_length",
    "seeded",
    "train_network",
]

F32 = npt.NDArray[np.float32]
IntArray = npt.NDArray[np.intp]


def pick_device(name: str = "auto") -> torch.device:
    """The torch device `name` ("auto": CUDA when present, else CPU)."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name not in {"cpu", "cuda"}:
        raise ValueError(f"device must be auto, cpu or cuda, got {name!r}")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("device cuda asked for, but torch sees no CUDA device")
    return torch.device(name)


@contextmanager
def one_thread() -> Iterator[None]:
    """torch on one CPU thread inside: the small networks here run several times faster so
    on a shared machine, and the sums come out the same whatever the core count."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


@contextmanager
def seeded(seed: int) -> Iterator[None]:
    """torch seeded with `seed`, deterministic and on one CPU thread inside; the outer
    random state kept."""
    devices = list(range(torch.cuda.device_count())) if torch.cuda.is_available() else []
    was_deterministic = torch.are_deterministic_algorithms_enabled()
    with torch.random.fork_rng(devices=devices), one_thread():
        torch.manual_seed(seed)
        torch.use_deterministic_algorithms(True, warn_only=True)
        try:
            yield
        finally:
            torch.use_deterministic_algorithms(was_deterministic)


def resample_length(segments: F64, length: int) -> F64:
    """Segments (n, channels, samples) linearly resampled to `length` samples each."""
    samples = segments.shape[2]
    if samples == length:
        return segments
    if samples == 1:
        out: F64 = np.repeat(segments, length, axis=2)
        return out
    old = np.linspace(0.0, 1.0, samples)
    new = np.linspace(0.0, 1.0, length)
    right = np.clip(np.searchsorted(old, new, side="right"), 1, samples - 1)
    left = right - 1
    weight = (new - old[left]) / (old[right] - old[left])
    resampled: F64 = segments[..., left] * (1.0 - weight) + segments[..., right] * weight
    return resampled


def channel_stats(segments: F64) -> tuple[F64, F64]:
    """Per-channel mean and standard deviation (1 where a channel is constant)."""
    mean: F64 = segments.mean(axis=(0, 2))
    std: F64 = segments.std(axis=(0, 2))
    std = np.where(std > 1e-12, std, 1.0)
    return mean, std


def _stratified_random(codes: IntArray, fraction: float, rng: np.random.Generator) -> IntArray:
    picked: list[int] = []
    for code in np.unique(codes):
        members = np.flatnonzero(codes == code)
        take = round(fraction * len(members))
        if len(members) > 1:
            take = min(max(take, 1), len(members) - 1)
            picked += rng.choice(members, size=take, replace=False).tolist()
    return np.asarray(sorted(picked), dtype=np.intp)


def _grouped(codes: IntArray, groups: npt.NDArray[Any], fraction: float, seed: int) -> IntArray:
    """Validation rows: whole groups, about `fraction` of the rows, every class where a class
    has two groups or more (so that training keeps one)."""
    rng = np.random.default_rng(seed)
    names = np.unique(groups)
    order = rng.permutation(len(names))
    chosen: set[Any] = set()
    target = fraction * len(codes)
    for code in rng.permutation(np.unique(codes)):
        owners = [names[i] for i in order if np.any((groups == names[i]) & (codes == code))]
        if len(owners) >= 2 and not any(o in chosen for o in owners):
            chosen.add(owners[0])
    for i in order:
        if np.isin(groups, list(chosen)).sum() >= target:
            break
        candidate = chosen | {names[i]}
        remaining = codes[~np.isin(groups, list(candidate))]
        if set(np.unique(codes)) <= set(np.unique(remaining)):
            chosen = candidate
    return np.flatnonzero(np.isin(groups, list(chosen))).astype(np.intp)


def inner_split(
    codes: IntArray, groups: npt.NDArray[Any] | None, fraction: float, seed: int
) -> tuple[IntArray, IntArray]:
    """(train rows, validation rows): validation by whole groups when there are at least
    three of them, otherwise stratified at random; training always keeps every class."""
    rows = np.arange(len(codes))
    if groups is not None and len(np.unique(groups)) >= 3:
        val = _grouped(codes, np.asarray(groups), fraction, seed)
    else:
        val = _stratified_random(codes, fraction, np.random.default_rng(seed))
    if len(val) == 0 or len(val) == len(codes):
        val = _stratified_random(codes, fraction, np.random.default_rng(seed))
    train = np.setdiff1d(rows, val).astype(np.intp)
    return train, val


@dataclass
class Batch:
    """Network inputs and targets of some segments: x (n, channels, samples), extra
    features (n, k; k may be 0), target codes per head (n,), -1 where a head has none."""

    x: torch.Tensor
    extra: torch.Tensor
    targets: dict[str, torch.Tensor]

    def take(self, index: torch.Tensor) -> Batch:
        return Batch(
            self.x[index], self.extra[index], {k: v[index] for k, v in self.targets.items()}
        )

    def __len__(self) -> int:
        return int(self.x.shape[0])


Augment = Callable[[torch.Tensor, torch.Generator], torch.Tensor]


@dataclass(frozen=True)
class TrainSettings:
    """How `train_network` trains: optimiser, batches, epochs and early stopping."""

    lr: float = 1e-3
    weight_decay: float = 0.0
    batch_size: int = 32
    max_epochs: int = 100
    patience: int = 10
    head_weights: tuple[tuple[str, float], ...] = (("terrain", 1.0),)


@dataclass
class Curves:
    """Per-epoch training loss and accuracy (over the epoch's augmented mini-batches, in
    training mode), validation loss and accuracy (terrain head); `best_epoch` is the epoch
    (1-based) whose weights were kept, `max_epochs` the most the training could run."""

    train_loss: list[float] = field(default_factory=list)
    val_loss: list[float] = field(default_factory=list)
    val_accuracy: list[float] = field(default_factory=list)
    best_epoch: int = 0
    train_accuracy: list[float] = field(default_factory=list)
    max_epochs: int = 0

    def as_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, raw: dict[str, Any]) -> Curves:
        """The curves `as_json` wrote (files of earlier versions lack the training accuracy
        and `max_epochs`)."""
        return cls(
            train_loss=[float(v) for v in raw["train_loss"]],
            val_loss=[float(v) for v in raw["val_loss"]],
            val_accuracy=[float(v) for v in raw["val_accuracy"]],
            best_epoch=int(raw["best_epoch"]),
            train_accuracy=[float(v) for v in raw.get("train_accuracy", [])],
            max_epochs=int(raw.get("max_epochs", 0)),
        )


def _loss(
    outputs: dict[str, torch.Tensor],
    targets: dict[str, torch.Tensor],
    weights: dict[str, float],
) -> torch.Tensor:
    total = torch.zeros((), device=next(iter(outputs.values())).device)
    for head, logits in outputs.items():
        wanted = targets[head]
        if bool((wanted >= 0).any()):
            loss = nn.functional.cross_entropy(logits, wanted, ignore_index=-1)
            total = total + weights.get(head, 1.0) * loss
    return total


def _evaluate(net: nn.Module, data: Batch, weights: dict[str, float]) -> tuple[float, float]:
    net.eval()
    with torch.no_grad():
        outputs = net(data.x, data.extra)
        loss = float(_loss(outputs, data.targets, weights))
        predicted = outputs["terrain"].argmax(dim=1)
        accuracy = float((predicted == data.targets["terrain"]).float().mean())
    return loss, accuracy


def _epoch(
    net: nn.Module,
    data: Batch,
    optimiser: torch.optim.Optimizer,
    settings: TrainSettings,
    *,
    generator: torch.Generator,
    augment: Augment | None,
) -> tuple[float, float]:
    """One pass over `data` in shuffled mini-batches: (mean loss, terrain accuracy)."""
    net.train()
    order = torch.randperm(len(data), generator=generator).to(data.x.device)
    weights = dict(settings.head_weights)
    total, right, count = 0.0, 0, 0
    for start in range(0, len(data), settings.batch_size):
        batch = data.take(order[start : start + settings.batch_size])
        if len(batch) < 2 and len(data) >= 2:
            continue  # a lone sample gives batch norm nothing to normalise
        x = augment(batch.x, generator) if augment is not None else batch.x
        optimiser.zero_grad()
        outputs = net(x, batch.extra)
        loss = _loss(outputs, batch.targets, weights)
        loss.backward()  # type: ignore[no-untyped-call]
        optimiser.step()
        total += float(loss.detach()) * len(batch)
        predicted = outputs["terrain"].detach().argmax(dim=1)
        right += int((predicted == batch.targets["terrain"]).sum())
        count += len(batch)
    return total / max(count, 1), right / max(count, 1)


def train_network(
    net: nn.Module,
    train: Batch,
    val: Batch | None,
    settings: TrainSettings,
    *,
    seed: int,
    augment: Augment | None = None,
) -> Curves:
    """Train `net` in place; with `val`, keep the weights of the epoch with the lowest
    validation loss and stop `patience` epochs after it. Returns the curves."""
    optimiser = torch.optim.AdamW(
        net.parameters(), lr=settings.lr, weight_decay=settings.weight_decay
    )
    generator = torch.Generator().manual_seed(seed)
    weights = dict(settings.head_weights)
    curves = Curves(max_epochs=settings.max_epochs)
    best_loss, best_state = math.inf, copy.deepcopy(net.state_dict())
    for epoch in range(1, settings.max_epochs + 1):
        loss_now, accuracy_now = _epoch(
            net, train, optimiser, settings, generator=generator, augment=augment
        )
        curves.train_loss.append(loss_now)
        curves.train_accuracy.append(accuracy_now)
        if val is None or len(val) == 0:
            curves.best_epoch = epoch
            continue
        loss, accuracy = _evaluate(net, val, weights)
        curves.val_loss.append(loss)
        curves.val_accuracy.append(accuracy)
        if loss < best_loss - 1e-6:
            best_loss, best_state, curves.best_epoch = loss, copy.deepcopy(net.state_dict()), epoch
        elif epoch - curves.best_epoch >= settings.patience:
            break
    if val is not None and len(val):
        net.load_state_dict(best_state)
    net.eval()
    return curves


class NetworkModel:
    """The fitted part of a torch pipeline: networks `nets` (rebuilt from `net_config` by
    `build_net`) and numpy `arrays`; subclasses say how to build and feed them."""

    def __init__(self, settings: dict[str, Any]) -> None:
        self.settings = dict(settings)
        self.net_config: dict[str, Any] = {}
        self.arrays: dict[str, npt.NDArray[Any]] = {}
        self.nets: list[nn.Module] = []
        self.extra_json: dict[str, Any] = {}

    # subclasses ---------------------------------------------------------------------------
    def build_net(self, config: dict[str, Any]) -> nn.Module:
        raise NotImplementedError

    def inputs(self, segments: F64) -> tuple[F32, F32]:
        """The network's x (n, channels, samples) and extra features (n, k) of segments."""
        raise NotImplementedError

    # prediction ---------------------------------------------------------------------------
    def _device(self) -> torch.device:
        return pick_device(str(self.settings.get("device", "auto")))

    def head_probabilities(self, segments: F64, head: str = "terrain") -> F64:
        """Softmax of head `head`, averaged over the ensemble's networks."""
        x, extra = self.inputs(segments)
        device = self._device()
        tx = torch.from_numpy(x).to(device)
        te = torch.from_numpy(extra).to(device)
        total: F64 | None = None
        for net in self.nets:
            net.to(device).eval()
            with torch.no_grad(), one_thread():
                chunks = [
                    net(tx[i : i + 512], te[i : i + 512])[head].double()
                    for i in range(0, len(tx), 512)
                ]
            probs = torch.softmax(torch.cat(chunks), dim=1).cpu().numpy()
            total = probs if total is None else total + probs
        assert total is not None
        out: F64 = total / len(self.nets)
        return out

    def predict_proba(self, segments: F64) -> F64:
        return self.head_probabilities(segments, "terrain")

    def predict(self, segments: F64) -> IntArray:
        out: IntArray = np.argmax(self.predict_proba(segments), axis=1).astype(np.intp)
        return out

    # persistence --------------------------------------------------------------------------
    def payload(self) -> tuple[dict[str, Any], dict[str, npt.NDArray[Any]]]:
        """(JSON-able description, numpy arrays) from which `restore` rebuilds this model."""
        arrays = {f"array.{k}": np.ascontiguousarray(v) for k, v in self.arrays.items()}
        for i, net in enumerate(self.nets):
            for name, tensor in net.state_dict().items():
                arrays[f"net{i}.{name}"] = tensor.detach().cpu().contiguous().numpy()
        meta = {
            "settings": self.settings,
            "net_config": self.net_config,
            "n_nets": len(self.nets),
            "extra": self.extra_json,
        }
        return meta, arrays

    def restore(self, meta: dict[str, Any], arrays: dict[str, npt.NDArray[Any]]) -> None:
        """Rebuild from `payload`'s output; a missing or misshapen tensor is a ValueError."""
        self.settings = dict(meta["settings"])
        self.net_config = dict(meta["net_config"])
        self.extra_json = dict(meta.get("extra", {}))
        self.arrays = {k[6:]: v for k, v in arrays.items() if k.startswith("array.")}
        self.nets = []
        for i in range(int(meta["n_nets"])):
            net = self.build_net(self.net_config)
            prefix = f"net{i}."
            state = {k[len(prefix) :]: torch.from_numpy(v.copy()) for k, v in arrays.items()
                     if k.startswith(prefix)}  # fmt: skip
            net.load_state_dict(state, strict=True)
            net.eval()
            self.nets.append(net)
