"""What both embedding estimators share: hyperparameters, the fitted check and a plain-types state.

:class:`EstimatorState` is the base of :class:`rgbdpose.embedding.estimators.LocalFeatureEmbedding` and
:class:`rgbdpose.embedding.global_embedding.GlobalEmbedding`; it lives apart from both so that neither
estimator's module imports the other's.
"""

from __future__ import annotations

from rgbdpose.errors import NotFittedError

__all__ = ["EstimatorState", "check_n_components"]


def check_n_components(n_components: int, n_nodes: int, what: str) -> None:
    if not 1 <= n_components < n_nodes:
        raise ValueError(
            f"expected 1 <= n_components < the number of {what} ({n_nodes}), got n_components = {n_components}; "
            "lower n_components or add training data"
        )


class EstimatorState:
    """get_params, the fitted check and the plain-types state of both estimators."""

    _params: tuple[str, ...] = ()
    _fitted: tuple[str, ...] = ()

    def get_params(self) -> dict:
        return {p: getattr(self, p) for p in self._params}

    def _check_fitted(self, method: str) -> None:
        if not hasattr(self, self._fitted[0]):
            raise NotFittedError(f"{type(self).__name__}.{method} called before fit; call fit(...) first")

    def to_state(self) -> dict:
        """Hyperparameters and fitted state as a dict of plain types and tensors."""
        self._check_fitted("to_state")
        return {
            "class": type(self).__name__,
            "params": self.get_params(),
            "fitted": {k: getattr(self, k) for k in self._fitted},
        }

    @classmethod
    def from_state(cls, state: dict):
        """Rebuild a fitted estimator from :meth:`to_state`'s dict.

        Fitted keys must match exactly; a hyperparameter added after the state was written
        (absent from it) takes its default.
        """
        if state.get("class") != cls.__name__:
            raise ValueError(f"expected a state of class {cls.__name__}, got {state.get('class')!r}")
        if not set(state["params"]) <= set(cls._params) or set(state["fitted"]) != set(cls._fitted):
            raise ValueError(
                f"state keys do not match {cls.__name__}: params {sorted(state['params'])}, "
                f"fitted {sorted(state['fitted'])}"
            )
        obj = cls(**state["params"])
        for k, v in state["fitted"].items():
            setattr(obj, k, v)
        return obj
