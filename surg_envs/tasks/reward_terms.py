"""Rewards as named weighted terms: ``reward = sum_i weight_i * term_i``, every term and weight reported."""

from __future__ import annotations

from collections.abc import Mapping

from surg_envs.validation import check_number


class RewardTerms:
    """Weights for a fixed set of named terms; ``combine`` returns the weighted sum.

    ``defaults`` gives the names and default weights; ``overrides`` (from the env's ``reward_weights`` argument)
    may change any of them but may not add unknown names.
    """

    def __init__(self, defaults: Mapping[str, float], overrides: Mapping[str, float] | None = None):
        weights = dict(defaults)
        if overrides is not None and not isinstance(overrides, Mapping):
            raise ValueError(f"reward_weights must be a mapping of term -> weight (terms: {sorted(weights)}), "
                             f"got {overrides!r}")
        for name, value in (overrides or {}).items():
            if name not in weights:
                raise ValueError(f"reward_weights has unknown term {name!r}; valid terms: {sorted(weights)}")
            weights[name] = check_number(f"reward_weights[{name!r}]", value, -1e6, 1e6)
        self.weights = weights

    def zero_terms(self) -> dict[str, float]:
        """Every term at 0 (reset, and steps where nothing was simulated)."""
        return dict.fromkeys(self.weights, 0.0)

    def combine(self, terms: Mapping[str, float]) -> float:
        return float(self.combine_batch(terms))

    def combine_batch(self, terms: Mapping):
        """The weighted sum of terms that may be arrays (one entry per env of a batch)."""
        return sum(self.weights[k] * terms[k] for k in self.weights)
