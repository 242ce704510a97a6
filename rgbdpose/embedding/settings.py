"""Settings of the embedding stage: the local-feature graph, the dHOG graph and their eigenmaps.

The only definition of these fields: ``embedding:`` in the run configuration is built from this
class (:mod:`rgbdpose.settings`), and the embedding cache is keyed by its values.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, Optional

from rgbdpose.settings import optional_positive_int, positive, positive_int, positive_or, setting, to_dict, validate

__all__ = ["EmbeddingSettings", "PAPER_DIMS"]

#: The paper's embedding dimensions, which ``"auto"`` uses when the category is large enough.
PAPER_DIMS = {"gb_dim": 100, "dhog_dim": 75}


@dataclass(frozen=True)
class EmbeddingSettings:
    """How one category's two embeddings are built (docs/embedding.md)."""

    #: Embedding dimensions (the paper's 100 and 75), or auto: the paper's value capped by
    #: what a category supports (dhog_dim < its training images, gb_dim < its local
    #: features - 1), with one warning line naming the value used. An explicit number that
    #: does not fit is an error.
    gb_dim: Any = setting(PAPER_DIMS["gb_dim"], check=positive_or("auto", integer=True))
    #: Dimensions of the dHOG embedding (the paper's 75; auto = the largest that fits a small category).
    dhog_dim: Any = setting(PAPER_DIMS["dhog_dim"], check=positive_or("auto", integer=True))
    #: Spatial affinity bandwidth (the paper's σ_x), in crop-normalised coordinates ([0, 1]).
    spatial_bandwidth: float = setting(0.25, check=positive)
    #: Feature affinity bandwidth (the paper's σ_f): a number, or "median" (median kNN distance).
    feature_bandwidth: Any = setting(1.1, check=positive_or("median"))
    #: Inter-image neighbours of each local feature in the local-feature graph (kNN, symmetrised).
    n_neighbors: int = setting(10, check=positive_int)
    #: Weight of the intra-image spatial affinity against the inter-image feature affinity (the
    #: key was ``embedding.alpha`` before; ``regression.alpha`` is the ridge λ).
    spatial_weight: float = 1.0
    #: Weight between-image affinities by the pose-manifold kernel (the paper's prior).
    pose_prior: bool = True
    #: The pose prior of the dHOG graph on its own (null follows pose_prior). Off by default: with
    #: it, the training images' depth coordinates are ordered by their own poses while a test
    #: image's cannot be, and fusion lost 3-5 points to that mismatch (docs/fusion.md).
    dhog_pose_prior: Optional[bool] = False
    #: Bandwidth (degrees) of the pose-manifold prior exp(-d(θ_p, θ_q)² / 2σ_θ²).
    sigma_theta: float = setting(30.0, check=positive)
    #: Eigensolver: eigh (dense), lobpcg or eigsh (sparse, iterative); auto picks by graph size.
    solver: Literal["auto", "eigh", "lobpcg", "eigsh"] = "auto"
    #: Working precision of the iterative eigensolvers (eigsh, lobpcg): single (float32, the default
    #: since 2026-12-24: about half the time of a default category's ARPACK solve; eigenvectors
    #: within a cosine of 0.99999 of double's, docs/benchmarks.md) or double (before). The dense
    #: eigh is always double.
    solver_precision: Literal["double", "single"] = "single"
    #: Bandwidth of the dHOG graph's RBF affinity: a number, or median (the median pairwise distance).
    dhog_sigma: Any = setting("median", check=positive_or("median"))
    #: The dHOG out-of-sample point is the affinity-weighted mean of this many most similar
    #: training images (null = all). Over all of them the mean shrinks test points to the
    #: centre of the embedding; 20 raised dHOG-only accuracy from 57.1 to 61.0 % on the
    #: embedded set (docs/embedding.md).
    dhog_oos_neighbors: Optional[int] = setting(None, check=optional_positive_int)
    #: Between-image neighbour search of the local graph: exact (brute force, O(M^2) in the
    #: M local features) or approx (a faiss HNSW index, about O(M log M), needs
    #: `pip install 'rgbdpose[fast]'`; recall 0.996 against exact on a protocol-sized
    #: category, see docs/embedding.md). On CUDA both run the exact search.
    knn: Literal["exact", "approx"] = "exact"

    def __post_init__(self) -> None:
        validate(self, "embedding")

    def to_dict(self) -> dict:
        return to_dict(self)

    @property
    def depth_pose_prior(self) -> bool:
        """Whether the dHOG graph carries the pose prior (``dhog_pose_prior``, else ``pose_prior``)."""
        return self.pose_prior if self.dhog_pose_prior is None else bool(self.dhog_pose_prior)
