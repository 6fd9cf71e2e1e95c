"""The fitted network models behind the learned pipelines (torch; imported lazily).

- `SailRCNNModel`: steps resampled to `length` samples, standardised per channel, into
  `SailRNet`; with `features` "all" or "control", SAIL-R's hand features (median-imputed,
  standardised) join before the first FC layer. One network, early stopping on an inner
  validation split grouped by run.
- `ResNetModel`: windows standardised per channel into `ResNet1D`, trained with
  augmentation (random circular time shift, amplitude scaling, Gaussian jitter) and early
  stopping on an inner split grouped by run; `n_models` networks of different seeds are
  averaged (their softmax).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from terrainlog.features.channels import MissingChannelsError, drive_joint_hint
from terrainlog.features.segments import F64
from terrainlog.features.steps import StepFeatures, step_features
from terrainlog.models.contrastive import fit_gmm, fit_reducer, knn_proba
from terrainlog.models.networks import LSTMAutoencoder, build_network
from terrainlog.models.torchnet import (
    F32,
    Batch,
    NetworkModel,
    TrainSettings,
    channel_stats,
    inner_split,
    one_thread,
    pick_device,
    resample_length,
    seeded,
    train_network,
)

__all__ = [
    "CONTROL_MARKERS",
    "ContrastiveModel",
    "ResNetModel",
    "SailRCNNModel",
    "SpectralModel",
    "hierarchical_loss",
    "log_spectra",
]

CONTROL_MARKERS = (".rpm.", ".current.")  # control inputs among SAIL-R's step features

Targets = dict[str, npt.NDArray[np.intp]]


def _standardised(x: F64, mean: F64, std: F64) -> F32:
    out: F32 = ((x - mean[None, :, None]) / std[None, :, None]).astype(np.float32)
    return out


def _head_sizes(targets: Targets) -> dict[str, int]:
    return {h: int(c.max()) + 1 for h, c in targets.items() if bool((c >= 0).any())}


def _batch(x: F32, extra: F32, targets: Targets, rows: Any, device: torch.device) -> Batch:
    return Batch(
        torch.from_numpy(x[rows]).to(device),
        torch.from_numpy(extra[rows]).to(device),
        {h: torch.from_numpy(c[rows].astype(np.int64)).to(device) for h, c in targets.items()},
    )


class SailRCNNModel(NetworkModel):
    """SAIL-R's CNN on resampled steps, with hand features as the variant says."""

    def build_net(self, config: dict[str, Any]) -> torch.nn.Module:
        return build_network(config)

    def _step_features(self, segments: F64) -> tuple[list[str], F64]:
        s = self.settings
        features = StepFeatures(tuple(s["channel_names"]), float(s["rate_hz"]), s["drive_joint"])
        names, values = step_features(segments, features._channels(), float(s["rate_hz"]),
                                      s["drive_joint"])  # fmt: skip
        if s["features"] == "control":
            keep = [i for i, n in enumerate(names) if any(m in n for m in CONTROL_MARKERS)]
            if not keep:
                have = tuple(s["channel_names"])
                raise MissingChannelsError(
                    "sailr-cnn with control-input features",
                    [f"joints/<foot>{s['drive_joint']}.velocity or .current"],
                    have,
                    drive_joint_hint(have, features._channels().feet),
                )
            names, values = [names[i] for i in keep], values[:, keep]
        return names, values

    def _fit_features(self, segments: F64) -> None:
        if self.settings["features"] == "raw":
            self.extra_json["feature_names"] = []
            return
        names, values = self._step_features(segments)
        median = np.nanmedian(np.where(np.isfinite(values), values, np.nan), axis=0)
        median = np.where(np.isfinite(median), median, 0.0)
        filled = np.where(np.isfinite(values), values, median)
        mean, std = filled.mean(axis=0), filled.std(axis=0)
        self.arrays.update(
            feature_median=median, feature_mean=mean, feature_std=np.where(std > 1e-12, std, 1.0)
        )
        self.extra_json["feature_names"] = names

    def _extra(self, segments: F64) -> F32:
        if self.settings["features"] == "raw":
            return np.zeros((len(segments), 0), dtype=np.float32)
        _names, values = self._step_features(segments)
        a = self.arrays
        filled = np.where(np.isfinite(values), values, a["feature_median"])
        out: F32 = ((filled - a["feature_mean"]) / a["feature_std"]).astype(np.float32)
        return out

    def inputs(self, segments: F64) -> tuple[F32, F32]:
        x = resample_length(segments, int(self.settings["length"]))
        return _standardised(x, self.arrays["mean"], self.arrays["std"]), self._extra(segments)

    def fit(self, segments: F64, targets: Targets, groups: Any) -> None:
        s = self.settings
        mean, std = channel_stats(resample_length(segments, int(s["length"])))
        self.arrays = {"mean": mean, "std": std}
        self._fit_features(segments)
        x, extra = self.inputs(segments)
        heads = _head_sizes(targets)
        self.net_config = {
            "kind": "sailr",
            "in_channels": int(x.shape[1]),
            "length": int(s["length"]),
            "n_extra": int(extra.shape[1]),
            "n_terrain": heads["terrain"],
            "n_class": heads.get("class", 0),
            "width": int(s["width"]),
            "hidden": int(s["hidden"]),
            "dropout": float(s["dropout"]),
        }
        seed = int(s["random_state"])
        train_rows, val_rows = inner_split(targets["terrain"], groups, s["val_fraction"], seed)
        device = pick_device(str(s["device"]))
        settings = TrainSettings(
            lr=float(s["lr"]),
            batch_size=int(s["batch_size"]),
            max_epochs=int(s["max_epochs"]),
            patience=int(s["patience"]),
            head_weights=(("terrain", 1.0), ("class", 1.0)),
        )
        with seeded(seed):
            net = self.build_net(self.net_config).to(device)
            train = _batch(x, extra, targets, train_rows, device)
            val = _batch(x, extra, targets, val_rows, device)
            curves = train_network(net, train, val, settings, seed=seed)
        self.nets = [net.cpu()]
        self.extra_json["curves"] = [curves.as_json()]


def _fit_ensemble(
    model: NetworkModel, inputs: tuple[F32, F32], targets: Targets, groups: Any, augment: Any
) -> None:
    """Train `n_models` networks of `model.net_config` (AdamW, early stopping on an inner
    split of whole runs), each with its own seed and split; their curves into extra_json."""
    s, (x, extra) = model.settings, inputs
    device = pick_device(str(s["device"]))
    settings = TrainSettings(
        lr=float(s["lr"]),
        weight_decay=float(s["weight_decay"]),
        batch_size=int(s["batch_size"]),
        max_epochs=int(s["max_epochs"]),
        patience=int(s["patience"]),
    )
    model.nets, curves = [], []
    for member in range(int(s["n_models"])):
        seed = int(s["random_state"]) + 1000 * member
        train_rows, val_rows = inner_split(targets["terrain"], groups, s["val_fraction"], seed)
        with seeded(seed):
            net = model.build_net(model.net_config).to(device)
            train = _batch(x, extra, targets, train_rows, device)
            val = _batch(x, extra, targets, val_rows, device)
            trained = train_network(net, train, val, settings, seed=seed, augment=augment)
            curves.append(trained.as_json())
        model.nets.append(net.cpu())
    model.extra_json["curves"] = curves


def _augment(shift: float, scale: float, jitter: float) -> Any:
    def augment(x: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        n, _c, t = x.shape
        out = x
        if shift > 0:
            steps = int(torch.randint(-int(shift * t), int(shift * t) + 1, (1,),
                                      generator=generator))  # fmt: skip
            out = torch.roll(out, steps, dims=2)
        if scale > 0:
            factor = 1.0 + scale * (2 * torch.rand((n, 1, 1), generator=generator) - 1)
            out = out * factor.to(x.device)
        if jitter > 0:
            noise = torch.randn(out.shape, generator=generator).to(x.device)
            out = out + jitter * noise
        return out

    return augment


class ResNetModel(NetworkModel):
    """An ensemble of small 1D ResNets on standardised windows, trained with augmentation."""

    def build_net(self, config: dict[str, Any]) -> torch.nn.Module:
        return build_network(config)

    def _pooled(self, segments: F64) -> F64:
        k = int(self.settings.get("downsample", 1))
        usable = segments.shape[2] // k * k
        if k <= 1 or usable < k * 8:
            return segments
        n, c, _t = segments.shape
        pooled: F64 = segments[:, :, :usable].reshape(n, c, usable // k, k).mean(axis=3)
        return pooled

    def inputs(self, segments: F64) -> tuple[F32, F32]:
        x = _standardised(self._pooled(segments), self.arrays["mean"], self.arrays["std"])
        return x, np.zeros((len(segments), 0), dtype=np.float32)

    def fit(self, segments: F64, targets: Targets, groups: Any) -> None:
        s = self.settings
        mean, std = channel_stats(self._pooled(segments))
        self.arrays = {"mean": mean, "std": std}
        x, extra = self.inputs(segments)
        self.net_config = {
            "kind": "resnet1d",
            "in_channels": int(x.shape[1]),
            "n_terrain": _head_sizes(targets)["terrain"],
            "width": int(s["width"]),
            "dropout": float(s["dropout"]),
        }
        augment = _augment(float(s["shift"]), float(s["scale"]), float(s["jitter"]))
        _fit_ensemble(self, (x, extra), targets, groups, augment)


def _contrast(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Cross-entropy over groups: within each group g, item n of `a` must pick item n of
    `b` among the 2N - 1 other items of both (raw dot products). a, b: (G, N, C)."""
    n = a.shape[1]
    if n < 2:
        return a.new_zeros(())
    z = torch.cat([a, b], dim=1)
    similarity = z @ z.transpose(1, 2)
    eye = torch.eye(2 * n, dtype=torch.bool, device=z.device)
    similarity = similarity.masked_fill(eye, float("-inf"))
    target = torch.cat([torch.arange(n, 2 * n), torch.arange(0, n)]).to(z.device)
    groups = z.shape[0]
    return nn.functional.cross_entropy(
        similarity.reshape(groups * 2 * n, 2 * n), target.repeat(groups)
    )


def _ssim_loss(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """-log((1 + SSIM) / 2) over the feature axis of each (instance, timestamp)."""
    c1, c2 = 1e-4, 9e-4
    mu_a, mu_b = a.mean(dim=-1), b.mean(dim=-1)
    var_a, var_b = a.var(dim=-1, unbiased=False), b.var(dim=-1, unbiased=False)
    cov = ((a - mu_a[..., None]) * (b - mu_b[..., None])).mean(dim=-1)
    ssim = ((2 * mu_a * mu_b + c1) * (2 * cov + c2)) / (
        (mu_a**2 + mu_b**2 + c1) * (var_a + var_b + c2)
    )
    return -torch.log(((1 + ssim) / 2).clamp_min(1e-6)).mean()


def hierarchical_loss(z1: torch.Tensor, z2: torch.Tensor, ssim_weight: float) -> torch.Tensor:
    """TS2Vec's hierarchical contrastive loss (instance and temporal terms at each level of
    max-pooling over time by 2; the instance term again at length 1) plus `ssim_weight`
    times the SSIM term on each level; divided by the number of levels. z: (B, T, C)."""
    total, levels = z1.new_zeros(()), 0
    while z1.shape[1] > 1:
        total = total + _contrast(z1.transpose(0, 1), z2.transpose(0, 1)) + _contrast(z1, z2)
        if ssim_weight:
            total = total + ssim_weight * _ssim_loss(z1, z2)
        levels += 1
        z1 = nn.functional.max_pool1d(z1.transpose(1, 2), 2).transpose(1, 2)
        z2 = nn.functional.max_pool1d(z2.transpose(1, 2), 2).transpose(1, 2)
    total = total + _contrast(z1.transpose(0, 1), z2.transpose(0, 1))
    if ssim_weight:
        total = total + ssim_weight * _ssim_loss(z1, z2)
    return total / (levels + 1)


def _crops(length: int, generator: torch.Generator) -> tuple[int, int, int, int]:
    """(start 1, start of the overlap, end of the overlap, end 2) of two random crops."""

    def draw(low: int, high: int) -> int:
        return int(torch.randint(low, high, (1,), generator=generator))

    overlap = draw(2, length + 1) if length >= 2 else 1
    left = draw(0, length - overlap + 1)
    right = left + overlap
    return draw(0, left + 1), left, right, draw(right, length + 1)


class ContrastiveModel(NetworkModel):
    """Encoder (trained without labels), linear reduction, GMM and KNN bank."""

    def build_net(self, config: dict[str, Any]) -> torch.nn.Module:
        return build_network(config)

    def _x(self, segments: F64) -> F32:
        x = resample_length(segments, int(self.settings["length"]))
        return _standardised(x, self.arrays["mean"], self.arrays["std"])

    def inputs(self, segments: F64) -> tuple[F32, F32]:
        return self._x(segments), np.zeros((len(segments), 0), dtype=np.float32)

    def _net_config(self, channels: int) -> dict[str, Any]:
        s = self.settings
        kind = str(s["encoder"])
        if kind.startswith("ts2vec"):
            return {"kind": "dilated", "in_channels": channels, "hidden": int(s["hidden"]),
                    "output_dims": int(s["output_dims"]), "depth": int(s["depth"])}  # fmt: skip
        if kind == "lstm-ae":
            return {
                "kind": "lstm-ae",
                "in_channels": channels,
                "output_dims": int(s["output_dims"]),
            }
        return {"kind": "rocket", "in_channels": channels, "length": int(s["length"]),
                "n_kernels": max(1, int(s["output_dims"]) // 2)}  # fmt: skip

    def _train_encoder(self, net: torch.nn.Module, x: torch.Tensor, seed: int) -> list[float]:
        s = self.settings
        if s["encoder"] == "rocket":
            return []
        generator = torch.Generator().manual_seed(seed)
        optimiser = torch.optim.AdamW(net.parameters(), lr=float(s["lr"]))
        batch = min(int(s["batch_size"]), len(x))
        losses: list[float] = []
        net.train()
        for _ in range(int(s["n_iters"])):
            rows = torch.randint(0, len(x), (batch,), generator=generator).to(x.device)
            xb = x[rows]
            optimiser.zero_grad()
            if s["encoder"] == "lstm-ae":
                assert isinstance(net, LSTMAutoencoder)
                loss = nn.functional.mse_loss(net.reconstruct(net(xb)), xb)
            else:
                start, left, right, end = _crops(xb.shape[2], generator)
                z1 = net(xb[:, :, start:right], mask_p=0.5)[:, left - start :]
                z2 = net(xb[:, :, left:end], mask_p=0.5)[:, : right - left]
                weight = float(s["ssim_weight"]) if s["encoder"] == "ts2vec-ssim" else 0.0
                loss = hierarchical_loss(z1, z2, weight)
            loss.backward()  # type: ignore[no-untyped-call]
            optimiser.step()
            losses.append(float(loss.detach()))
        net.eval()
        return losses

    def _represent(self, segments: F64) -> F64:
        x = torch.from_numpy(self._x(segments)).to(self._device())
        net = self.nets[0].to(self._device()).eval()
        chunks = []
        with torch.no_grad(), one_thread():
            for i in range(0, len(x), 256):
                out = net(x[i : i + 256])
                chunks.append(out if out.ndim == 2 else out.max(dim=1).values)
        features = torch.cat(chunks).double().cpu().numpy()
        scaled: F64 = (features - self.arrays["r_mean"]) / self.arrays["r_std"]
        return scaled

    def embed(self, segments: F64) -> F64:
        a = self.arrays
        reduced = (self._represent(segments) - a["offset"]) @ a["projection"]
        out: F64 = (reduced - a["z_min"]) / a["z_span"]
        return out

    def predict_proba(self, segments: F64) -> F64:
        a = self.arrays
        n_classes = int(self.extra_json["n_classes"])
        return knn_proba(
            a["bank"], a["bank_codes"].astype(np.intp), n_classes, self.embed(segments),
            int(self.settings["n_neighbors"]),
        )  # fmt: skip

    def fit(self, segments: F64, targets: Targets, groups: Any) -> None:
        s = self.settings
        codes = targets["terrain"]
        seed = int(s["random_state"])
        mean, std = channel_stats(resample_length(segments, int(s["length"])))
        self.arrays = {"mean": mean, "std": std}
        x = self._x(segments)
        self.net_config = self._net_config(int(x.shape[1]))
        device = pick_device(str(s["device"]))
        with seeded(seed):
            config = dict(self.net_config)
            if config["kind"] == "rocket":
                config["draw"] = True
            net = build_network(config).to(device)
            losses = self._train_encoder(net, torch.from_numpy(x).to(device), seed)
        self.nets = [net.cpu()]
        self.arrays.update(r_mean=np.zeros(1), r_std=np.ones(1))
        raw = self._represent(segments)
        r_mean, r_std = raw.mean(axis=0), raw.std(axis=0)
        self.arrays.update(r_mean=r_mean, r_std=np.where(r_std > 1e-12, r_std, 1.0))
        self._fit_head(self._represent(segments), codes, seed)
        self.extra_json["curves"] = [{"train_loss": losses}]

    def _fit_head(self, features: F64, codes: npt.NDArray[np.intp], seed: int) -> None:
        s = self.settings
        offset, projection = fit_reducer(
            str(s["reducer"]), features, codes, int(s["n_dims"]),
            seed=seed, limit=int(s["max_fit_samples"]),
        )  # fmt: skip
        reduced = (features - offset) @ projection
        z_min, z_span = reduced.min(axis=0), np.ptp(reduced, axis=0)
        z_span = np.where(z_span > 1e-12, z_span, 1.0)
        points = (reduced - z_min) / z_span
        n_classes = int(codes.max()) + 1
        k = int(s["n_components"]) or n_classes
        weights, means, covariances = fit_gmm(points, k, int(s["n_init"]), seed)
        self.arrays.update(offset=offset, projection=projection, z_min=z_min, z_span=z_span,
                           gmm_weights=weights, gmm_means=means, gmm_covariances=covariances,
                           bank=points, bank_codes=codes.astype(np.int64))  # fmt: skip
        self.extra_json["n_classes"] = n_classes
        self.extra_json["attribute_names"] = [f"attribute_{i + 1}" for i in range(points.shape[1])]


def log_spectra(segments: F64, bin_pool: int) -> tuple[F64, F64]:
    """(log-magnitude spectra (n, channels, bins), per-channel mean and std (n, 2 channels))
    of each window: the rfft of the window minus its mean, bins 1 .. n/2 averaged in
    groups of `bin_pool`."""
    mean = segments.mean(axis=2)
    spectrum = np.abs(np.fft.rfft(segments - mean[..., None], axis=2))[:, :, 1:]
    usable = spectrum.shape[2] // bin_pool * bin_pool
    n, c = segments.shape[:2]
    if usable >= bin_pool:
        spectrum = spectrum[:, :, :usable].reshape(n, c, usable // bin_pool, bin_pool).mean(axis=3)
    logs: F64 = np.log(spectrum + 1e-8)
    stats: F64 = np.concatenate([mean, segments.std(axis=2)], axis=1)
    return logs, stats


def _spectral_augment(gain: float, jitter: float) -> Any:
    def augment(x: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        n, c, _b = x.shape
        out = x
        if gain > 0:
            offsets = gain * (2 * torch.rand((n, c, 1), generator=generator) - 1)
            out = out + offsets.to(x.device)
        if jitter > 0:
            out = out + jitter * torch.randn(out.shape, generator=generator).to(x.device)
        return out

    return augment


class SpectralModel(NetworkModel):
    """An ensemble of SAIL-R-style conv nets over the log spectra of windows, with the
    windows' channel means and spreads joined before the FC layers."""

    def build_net(self, config: dict[str, Any]) -> torch.nn.Module:
        return build_network(config)

    def inputs(self, segments: F64) -> tuple[F32, F32]:
        logs, stats = log_spectra(segments, int(self.settings["bin_pool"]))
        a = self.arrays
        x = _standardised(logs, a["mean"], a["std"])
        extra: F32 = ((stats - a["stats_mean"]) / a["stats_std"]).astype(np.float32)
        return x, extra

    def fit(self, segments: F64, targets: Targets, groups: Any) -> None:
        s = self.settings
        logs, stats = log_spectra(segments, int(s["bin_pool"]))
        mean, std = channel_stats(logs)
        s_std = stats.std(axis=0)
        self.arrays = {"mean": mean, "std": std, "stats_mean": stats.mean(axis=0),
                       "stats_std": np.where(s_std > 1e-12, s_std, 1.0)}  # fmt: skip
        x, extra = self.inputs(segments)
        self.net_config = {
            "kind": "sailr",
            "in_channels": int(x.shape[1]),
            "length": int(x.shape[2]),
            "n_extra": int(extra.shape[1]),
            "n_terrain": _head_sizes(targets)["terrain"],
            "width": int(s["width"]),
            "hidden": int(s["hidden"]),
            "dropout": float(s["dropout"]),
        }
        augment = _spectral_augment(float(s["gain"]), float(s["jitter"]))
        _fit_ensemble(self, (x, extra), targets, groups, augment)


ROCKET_PARTS = ("channels_per_combination", "channel_indices", "dilations",
                "features_per_dilation", "biases")  # fmt: skip
FUSION_WEIGHTS = tuple(np.round(np.linspace(0.0, 1.0, 11), 2).tolist())
FUSION_TEMPERATURES = (1.0, 3.0, 10.0, 30.0)


def rocket_features(segments: F64, parameters: tuple[npt.NDArray[Any], ...]) -> F64:
    """MiniRocket's features of `segments` with fitted `parameters` (aeon's transform on one
    numba thread)."""
    from aeon.transformations.collection.convolution_based import _minirocket  # type: ignore[import-untyped,unused-ignore]
    from numba import get_num_threads, set_num_threads  # type: ignore[import-untyped,unused-ignore]

    x = np.ascontiguousarray(segments, dtype=np.float32)
    indices = _minirocket.MiniRocket._indices
    before = get_num_threads()
    set_num_threads(1)
    try:
        if x.shape[1] == 1:
            out = _minirocket._static_transform_uni(x[:, 0], parameters, indices)
        else:
            out = _minirocket._static_transform_multi(x, parameters, indices)
    finally:
        set_num_threads(before)
    features: F64 = np.asarray(out, dtype=np.float64)
    return features


def fused(network: F64, decision: F64, weight: float, temperature: float) -> F64:
    """w * network probabilities + (1 - w) * softmax(T * ridge decision)."""
    from terrainlog.models.base import softmax_scores

    ridge = softmax_scores(temperature * decision, network.shape[1])
    out: F64 = weight * network + (1.0 - weight) * ridge
    return out


def choose_fusion(network: F64, decision: F64, codes: npt.NDArray[np.intp]) -> tuple[float, ...]:
    """(accuracy, w, T) of the most accurate fusion on held-out segments; ties go to the w
    nearest 0.5, then the higher w, then the higher T."""
    best: tuple[float, float, float, float] | None = None
    for weight in FUSION_WEIGHTS:
        for temperature in FUSION_TEMPERATURES:
            right = float((fused(network, decision, weight, temperature).argmax(1) == codes).mean())
            key = (right, -abs(weight - 0.5), weight, temperature)
            if best is None or key > best:
                best = key
    assert best is not None
    return best[0], best[2], best[3]


class RocketSpectralModel(NetworkModel):
    """MiniRocket + ridge and one spectral network, fitted on the inner training runs and
    fused with a weight chosen on the held-out runs."""

    def build_net(self, config: dict[str, Any]) -> torch.nn.Module:
        return build_network(config)

    def _spectral(self) -> SpectralModel:
        """The network part as a SpectralModel sharing this model's net and arrays."""
        part = SpectralModel({**self.settings, "n_models": 1})
        part.arrays = {k[9:]: v for k, v in self.arrays.items() if k.startswith("spectral.")}
        part.net_config, part.nets = self.net_config, self.nets
        return part

    def _parameters(self) -> tuple[npt.NDArray[Any], ...]:
        return tuple(self.arrays[f"rocket.{name}"] for name in ROCKET_PARTS)

    def _decision(self, segments: F64) -> F64:
        a = self.arrays
        scaled = rocket_features(segments, self._parameters()) / a["ridge_scale"]
        decision: F64 = scaled @ a["ridge_coef"].T + a["ridge_intercept"]
        return decision[:, 0] if decision.shape[1] == 1 else decision

    def inputs(self, segments: F64) -> tuple[F32, F32]:
        return self._spectral().inputs(segments)

    def predict_proba(self, segments: F64) -> F64:
        network = self._spectral().predict_proba(segments)
        weight, temperature = self.extra_json["fusion_weight"], self.extra_json["temperature"]
        return fused(network, self._decision(segments), float(weight), float(temperature))

    def _fit_rocket(self, segments: F64, codes: npt.NDArray[np.intp], seed: int) -> None:
        from aeon.transformations.collection.convolution_based import MiniRocket  # type: ignore[import-untyped,unused-ignore]
        from sklearn.linear_model import RidgeClassifierCV  # type: ignore[import-untyped,unused-ignore]

        s = self.settings
        rocket = MiniRocket(
            n_kernels=int(s["n_kernels"]),
            max_dilations_per_kernel=int(s["max_dilations_per_kernel"]),
            n_jobs=1,
            random_state=seed,
        )
        rocket.fit(segments.astype(np.float32))
        parameters = tuple(np.asarray(p) for p in rocket.parameters)
        features = rocket_features(segments, parameters)
        scale = features.std(axis=0)
        scale = np.where(scale > 0, scale, 1.0)
        ridge = RidgeClassifierCV(alphas=np.logspace(-3, 3, 10)).fit(features / scale, codes)
        self.arrays.update(
            {f"rocket.{n}": p for n, p in zip(ROCKET_PARTS, parameters, strict=True)}
        )
        self.arrays.update(ridge_scale=scale, ridge_coef=np.atleast_2d(ridge.coef_),
                           ridge_intercept=np.atleast_1d(ridge.intercept_))  # fmt: skip

    def _fit_parts(
        self, segments: F64, codes: npt.NDArray[np.intp], groups: Any, seed: int
    ) -> SpectralModel:
        """Fit the network (its own early stopping split) and MiniRocket + ridge on these
        segments; returns the network part."""
        part = SpectralModel({**self.settings, "n_models": 1})
        part.fit(segments, {"terrain": codes}, groups)
        self.arrays = {f"spectral.{k}": v for k, v in part.arrays.items()}
        self.net_config, self.nets = part.net_config, part.nets
        self._fit_rocket(segments, codes, seed)
        self.extra_json["curves"] = part.extra_json["curves"]
        return part

    def fit(self, segments: F64, targets: Targets, groups: Any) -> None:
        s = self.settings
        codes, seed = targets["terrain"], int(s["random_state"])
        train_rows, val_rows = inner_split(codes, groups, float(s["val_fraction"]), seed)
        inner_groups = None if groups is None else np.asarray(groups)[train_rows]
        self.extra_json = {}
        part = self._fit_parts(segments[train_rows], codes[train_rows], inner_groups, seed)
        held_out, held = segments[val_rows], codes[val_rows]
        network, decision = part.predict_proba(held_out), self._decision(held_out)
        accuracy, weight, temperature = choose_fusion(network, decision, held)
        alone = {"network": fused(network, decision, 1.0, 1.0),
                 "ridge": fused(network, decision, 0.0, 1.0)}  # fmt: skip
        inner = {k: float((v.argmax(1) == held).mean()) for k, v in alone.items()}
        self.extra_json.update(fusion_weight=weight, temperature=temperature,
                               inner_accuracy={"fused": accuracy, **inner})  # fmt: skip
        if s["refit"]:
            self._fit_parts(segments, codes, groups, seed)
