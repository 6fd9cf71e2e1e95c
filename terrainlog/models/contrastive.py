"""contrastive-attributes: seed 000's terrain attribute extractor, in torch.

Contact segments (resampled to `length` samples, standardised per channel) go through an
encoder trained WITHOUT labels, then a supervised reduction to `n_dims` dimensions, a
Gaussian mixture whose components stand for terrain attributes, and a KNN classifier:

1. Encoder (`encoder`):
   - `ts2vec-ssim` (the seed): a TS2Vec-style dilated-conv encoder (`DilatedEncoder`:
     linear projection to `hidden`, binomial timestamp mask p = 0.5 in training, `depth`
     residual dilated blocks, a last block to `output_dims` = 320, dropout 0.1), trained on
     two overlapping random crops of each segment with the hierarchical contrastive loss
     (instance-wise and temporal terms at every level of max-pooling over time by 2, the
     instance term once more at length 1, divided by the number of levels) plus the seed's
     SSIM term on each level: -log((1 + SSIM) / 2) between the two views' representations
     of each timestamp (the shift keeps the logarithm defined where SSIM < 0). AdamW,
     `lr` 1e-3, batches of 8, `n_iters` iterations.
   - `ts2vec`: the same without the SSIM term (the seed's TS2Vec ablation).
   - `lstm-ae`: an LSTM autoencoder (per-step states of `output_dims`), trained to
     reconstruct the segment.
   - `rocket`: `output_dims` / 2 random dilated kernels (ROCKET: PPV and max), not trained.
   Instance vectors: the representation max-pooled over time (rocket's features directly),
   standardised.
2. Reduction (`reducer`): `nca` (scikit-learn's NCA, fitted on at most `max_fit_samples`
   segments), or the ablations `pca` and `lda` (LDA gives at most classes - 1 dimensions);
   the reduced space is scaled to [0, 1] per dimension on the training segments.
3. GMM (full covariances, `n_init` >= 5 initialisations) with `n_components` components
   (0: one per terrain of the training labels); a component's mean is that attribute
   cluster's coordinates, the estimated attributes of the segments it holds.
4. KNN (`n_neighbors`) on the reduced space classifies; its vote shares are the
   probabilities (the confidence).

After fit: `curves_` (the encoder's training loss per iteration, as one curve),
`embed(X)` (the [0, 1] reduced coordinates), `components(X)` (the GMM component of each
segment), `attributes(X)` (the coordinates of each segment's component mean, named
`attribute_names_`), `gmm_means_`, `gmm_covariances_`, `gmm_weights_`.
`attribute_metrics(model, X, y, measured)` gives the seed's metrics.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from terrainlog.features.segments import F64
from terrainlog.models.declare import Param, at_least, non_negative, one_of, positive
from terrainlog.models.learned import LearnedClassifier, NetworkParams, check_positive_integers

__all__ = [
    "ENCODERS",
    "REDUCERS",
    "AttributeMetrics",
    "ContrastiveAttributesClassifier",
    "attribute_metrics",
    "fit_gmm",
    "fit_reducer",
    "gmm_log_prob",
    "knn_proba",
]

ENCODERS = ("ts2vec-ssim", "ts2vec", "lstm-ae", "rocket")
REDUCERS = ("nca", "pca", "lda")
ENCODER_DOC = "ts2vec-ssim (the seed), ts2vec (no SSIM term), lstm-ae or rocket"
REDUCER_DOC = "reduction before the GMM and KNN: nca (the seed), pca or lda"


def fit_reducer(
    name: str,
    features: F64,
    codes: npt.NDArray[np.intp],
    n_dims: int,
    *,
    seed: int,
    limit: int,
) -> tuple[F64, F64]:
    """(offset, W) of a linear map z = (r - offset) @ W fitted by NCA, PCA or LDA."""
    rng = np.random.default_rng(seed)
    rows = np.arange(len(features))
    if len(rows) > limit:
        rows = np.sort(rng.choice(rows, size=limit, replace=False))
    sample, labels = features[rows], codes[rows]
    dims = max(1, min(n_dims, features.shape[1]))
    if name == "nca":
        from sklearn.neighbors import NeighborhoodComponentsAnalysis  # type: ignore[import-untyped,unused-ignore]

        nca = NeighborhoodComponentsAnalysis(n_components=dims, random_state=seed, max_iter=100)
        nca.fit(sample, labels)
        return np.zeros(features.shape[1]), np.asarray(nca.components_.T, dtype=np.float64)
    if name == "pca":
        from sklearn.decomposition import PCA  # type: ignore[import-untyped,unused-ignore]

        pca = PCA(n_components=dims, random_state=seed).fit(sample)
        return np.asarray(pca.mean_, dtype=np.float64), np.asarray(pca.components_.T)
    if name == "lda":
        from sklearn.discriminant_analysis import LinearDiscriminantAnalysis  # type: ignore[import-untyped,unused-ignore]

        dims = max(1, min(dims, len(np.unique(labels)) - 1))
        lda = LinearDiscriminantAnalysis(n_components=dims).fit(sample, labels)
        return np.asarray(lda.xbar_, dtype=np.float64), np.asarray(lda.scalings_[:, :dims])
    raise ValueError(f"reducer must be one of {', '.join(REDUCERS)}, got {name!r}")


def fit_gmm(points: F64, n_components: int, n_init: int, seed: int) -> tuple[F64, F64, F64]:
    """(weights, means, covariances) of a full-covariance Gaussian mixture."""
    from sklearn.mixture import GaussianMixture  # type: ignore[import-untyped,unused-ignore]

    k = max(1, min(n_components, len(points)))
    gmm = GaussianMixture(k, covariance_type="full", n_init=n_init, random_state=seed)
    gmm.fit(points)
    return (
        np.asarray(gmm.weights_, dtype=np.float64),
        np.asarray(gmm.means_, dtype=np.float64),
        np.asarray(gmm.covariances_, dtype=np.float64),
    )


def gmm_log_prob(points: F64, weights: F64, means: F64, covariances: F64) -> F64:
    """log(weight_k N(z; mean_k, cov_k)) of each point and component: (n, k)."""
    out = np.empty((len(points), len(weights)))
    d = points.shape[1]
    for k in range(len(weights)):
        chol = np.linalg.cholesky(covariances[k] + 1e-9 * np.eye(d))
        solved = np.linalg.solve(chol, (points - means[k]).T)
        log_det = 2.0 * np.log(np.diag(chol)).sum()
        quad = (solved**2).sum(axis=0)
        out[:, k] = np.log(weights[k]) - 0.5 * (quad + log_det + d * np.log(2 * np.pi))
    return out


def knn_proba(bank: F64, codes: npt.NDArray[np.intp], n_classes: int, points: F64, k: int) -> F64:
    """Vote shares of the k nearest bank points (Euclidean) of each point: (n, n_classes)."""
    k = max(1, min(k, len(bank)))
    out = np.zeros((len(points), n_classes))
    for start in range(0, len(points), 1024):
        chunk = points[start : start + 1024]
        dist = ((chunk[:, None, :] - bank[None, :, :]) ** 2).sum(axis=2)
        nearest = np.argsort(dist, axis=1, kind="stable")[:, :k]
        for j in range(k):
            np.add.at(out, (np.arange(start, start + len(chunk)), codes[nearest[:, j]]), 1.0)
    shares: F64 = out / k
    return shares


@dataclass(frozen=True)
class AttributeMetrics:
    """The seed's metrics of an attribute extractor on labelled segments."""

    knn_accuracy: float
    silhouette: float
    hungarian_rmse: float  # estimated vs measured attribute, matched terrains, [0, 1] scales
    pearson_r: float  # of the estimated against the measured attribute over terrains
    dimension: str  # which reduced coordinate (and orientation) is the estimate
    matched: dict[str, int]  # terrain -> GMM component

    def as_json(self) -> dict[str, Any]:
        return asdict(self)


def _matching(components: npt.NDArray[np.intp], labels: npt.NDArray[Any]) -> dict[str, int]:
    from scipy.optimize import linear_sum_assignment

    terrains = sorted({str(v) for v in labels})
    k = int(components.max()) + 1
    table = np.zeros((len(terrains), k))
    for t, terrain in enumerate(terrains):
        np.add.at(table[t], components[labels.astype(str) == terrain], 1.0)
    rows, cols = linear_sum_assignment(-table)
    return {terrains[r]: int(c) for r, c in zip(rows, cols, strict=True)}


def attribute_metrics(
    model: ContrastiveAttributesClassifier,
    X: object,
    y: npt.ArrayLike,
    measured: Mapping[str, float],
    *,
    silhouette_samples: int = 2000,
    seed: int = 0,
) -> AttributeMetrics:
    """KNN accuracy, silhouette of the reduced space by terrain, and the GMM's estimated
    attribute against `measured` (terrain -> value): components matched to terrains by the
    Hungarian algorithm on their co-occurrence; the estimate is the matched component
    mean's coordinate along the reduced dimension (and orientation, v or 1 - v) that
    correlates best with the measured values; RMSE against the measured values scaled to
    [0, 1] over the terrains, and Pearson r."""
    from scipy.stats import pearsonr
    from sklearn.metrics import silhouette_score  # type: ignore[import-untyped,unused-ignore]

    labels = np.asarray(y).astype(str)
    points = model.embed(X)
    accuracy = float((model.predict(X).astype(str) == labels).mean())
    size = min(silhouette_samples, len(points))
    silhouette = float(silhouette_score(points, labels, sample_size=size, random_state=seed))
    matched = _matching(model.components(X), labels)
    terrains = [t for t in matched if t in measured]
    truth = np.asarray([measured[t] for t in terrains], dtype=np.float64)
    span = truth.max() - truth.min() if len(truth) else 0.0
    scaled = (truth - truth.min()) / span if span > 0 else np.zeros_like(truth)
    best = (np.nan, np.nan, "none")
    for d in range(points.shape[1]):
        coordinate = np.asarray([model.gmm_means_[matched[t]][d] for t in terrains])
        for flip in (False, True):
            estimate = 1.0 - coordinate if flip else coordinate
            if len(terrains) < 3 or np.ptp(estimate) == 0 or span == 0:
                continue
            r = float(pearsonr(estimate, truth).statistic)
            if np.isnan(best[0]) or r > best[0]:
                rmse = float(np.sqrt(np.mean((estimate - scaled) ** 2)))
                best = (r, rmse, f"{'1 - ' if flip else ''}{model.attribute_names_[d]}")
    return AttributeMetrics(accuracy, silhouette, best[1], best[0], best[2], matched)


@dataclass(eq=False, repr=False, kw_only=True)
class ContrastiveAttributesClassifier(LearnedClassifier, NetworkParams):
    """contrastive-attributes: self-supervised encoder, NCA, GMM attributes, KNN (see the
    module)."""

    _fitted_json = ("curves_", "attribute_names_")
    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "encoder": Param(str, ENCODER_DOC, one_of(*ENCODERS)),
        "reducer": Param(str, REDUCER_DOC, one_of(*REDUCERS)),
        "length": Param(int, "samples each segment is resampled to", at_least(2)),
        "hidden": Param(int, "channels of the dilated blocks", positive),
        "output_dims": Param(int, "representation size (rocket: twice its kernels)", at_least(2)),
        "depth": Param(int, "dilated residual blocks (dilation 2^i)", positive),
        "n_iters": Param(int, "encoder training iterations", positive),
        "batch_size": Param(int, "segments per encoder iteration", at_least(2)),
        "lr": Param(float, "AdamW's learning rate of the encoder", positive),
        "ssim_weight": Param(float, "weight of the SSIM term (ts2vec-ssim)", non_negative),
        "n_dims": Param(int, "dimensions of the reduced space (the attributes)", positive),
        "n_components": Param(int, "GMM components (0: one per terrain)", non_negative),
        "n_init": Param(int, "GMM initialisations (at least 5)", at_least(5)),
        "n_neighbors": Param(int, "neighbours of the KNN classifier", positive),
        "max_fit_samples": Param(int, "segments NCA, PCA or LDA is fitted on at most", at_least(2)),
    }

    encoder: str = "ts2vec-ssim"
    reducer: str = "nca"
    length: int = 69
    hidden: int = 64
    output_dims: int = 320
    depth: int = 10
    n_iters: int = 200
    batch_size: int = 8
    ssim_weight: float = 1.0
    n_dims: int = 2
    n_components: int = 0
    n_init: int = 5
    n_neighbors: int = 5
    max_fit_samples: int = 2000

    def _check_params(self) -> None:
        super()._check_params()
        if self.encoder not in ENCODERS:
            raise ValueError(f"encoder must be one of {', '.join(ENCODERS)}, got {self.encoder!r}")
        if self.reducer not in REDUCERS:
            raise ValueError(f"reducer must be one of {', '.join(REDUCERS)}, got {self.reducer!r}")
        check_positive_integers(
            self, "length", "hidden", "output_dims", "depth", "n_iters", "batch_size"
        )
        if self.output_dims < 2 or self.length < 2 or self.batch_size < 2:
            raise ValueError("output_dims, length and batch_size must be at least 2")
        if self.n_init < 5:
            raise ValueError(f"n_init must be at least 5 (the GMM's restarts), got {self.n_init}")
        if self.n_dims < 1 or self.n_neighbors < 1 or self.n_components < 0:
            raise ValueError("n_dims and n_neighbors must be positive, n_components >= 0")
        if not self.lr > 0 or self.ssim_weight < 0 or self.max_fit_samples < 2:
            raise ValueError("lr must be positive, ssim_weight >= 0, max_fit_samples >= 2")

    def _model_class(self) -> type:
        from terrainlog.models.network_models import ContrastiveModel

        return ContrastiveModel

    def _after_fit(self) -> None:
        super()._after_fit()
        self.attribute_names_: list[str] = list(self.model_.extra_json["attribute_names"])

    @property
    def gmm_means_(self) -> F64:
        out: F64 = self.model_.arrays["gmm_means"]
        return out

    @property
    def gmm_covariances_(self) -> F64:
        out: F64 = self.model_.arrays["gmm_covariances"]
        return out

    @property
    def gmm_weights_(self) -> F64:
        out: F64 = self.model_.arrays["gmm_weights"]
        return out

    def embed(self, X: object) -> F64:
        """The reduced, [0, 1]-scaled coordinates of each segment: (n, n_dims)."""
        out: F64 = self.model_.embed(self._checked(X))
        return out

    def components(self, X: object) -> npt.NDArray[np.intp]:
        """The most probable GMM component of each segment."""
        points = self.embed(X)
        log_prob = gmm_log_prob(points, self.gmm_weights_, self.gmm_means_, self.gmm_covariances_)
        out: npt.NDArray[np.intp] = np.argmax(log_prob, axis=1).astype(np.intp)
        return out

    def attributes(self, X: object) -> list[dict[str, float]]:
        """Each segment's estimated attributes: its GMM component mean's coordinates, by
        `attribute_names_` (what predict can write into label events' attributes)."""
        means = self.gmm_means_[self.components(X)]
        return [
            {name: float(v) for name, v in zip(self.attribute_names_, row, strict=True)}
            for row in means
        ]
