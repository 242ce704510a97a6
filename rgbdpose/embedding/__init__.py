"""Embedding: the local-feature graph, Laplacian eigenmaps and their out-of-sample extensions.

See ``docs/embedding.md`` and ``docs/method.md`` §3.
"""

from .eigenmaps import DisconnectedGraphWarning, check_affinity, deterministic_sign, laplacian_eigenmaps
from .estimators import GlobalEmbedding, LocalFeatureEmbedding, NotFittedError
from .graph import knn_search, local_feature_graph, symmetrize_edges
from .out_of_sample import embed_out_of_sample
from .subspace import subspace_eigh

__all__ = [
    "DisconnectedGraphWarning",
    "GlobalEmbedding",
    "LocalFeatureEmbedding",
    "NotFittedError",
    "check_affinity",
    "deterministic_sign",
    "embed_out_of_sample",
    "knn_search",
    "laplacian_eigenmaps",
    "local_feature_graph",
    "subspace_eigh",
    "symmetrize_edges",
]
