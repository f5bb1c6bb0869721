"""Rewards as named weighted terms: ``reward = sum_i weight_i * term_i``, every term and weight reported."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from surg_envs.validation import check_bool, check_int, check_number

#: the name of the early-termination charge's term (weight -1 where an env charges it)
TERMINATION = "termination"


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


def remaining_steps(horizon_s: float, t, control_dt: float):
    """Control steps left to the horizon at time ``t`` (a terminating step's charge), ``max(0, round(.))``."""
    return np.maximum(0.0, np.round((horizon_s - np.asarray(t, dtype=float)) / control_dt))


def worst_step_reward(weights: Mapping[str, float], ranges: Mapping[str, tuple[float, float]]) -> float:
    """The lowest reward ``sum_i w_i term_i`` of one step when each term ``i`` of ``ranges`` lies in its
    ``(low, high)`` range: ``sum_i min(w_i low_i, w_i high_i)``."""
    return sum(min(weights[k] * lo, weights[k] * hi) for k, (lo, hi) in ranges.items())


class TerminationCharge:
    """The ``termination`` reward term of an env whose failures end the episode: zero except on a charged step
    (a terminating failure), where it is ``per_step`` times the control steps left to ``horizon_s``
    (:func:`remaining_steps`), at most ``charge_steps`` of them when ``charge_steps > 0``.

    ``per_step`` is the most a non-terminating step can cost: ``-worst_step_reward(weights, ranges)`` over the env's
    other terms, each at its cap (``ranges``, from the env's own limits), with the env's weights, so that ending the
    episode early is never cheaper than carrying on as badly as the env allows; ``per_step_charge`` computes it.

    ``charge_steps = N > 0`` caps the charge at ``N`` steps, for training with a discount ``gamma``: with
    ``N >= 1 / (1 - gamma)`` a crash still costs at least the discounted cost of the worst continuation forever,
    ``per_step / (1 - gamma)``, and the one-step charge no longer swamps the return's scale.
    """

    def __init__(self, per_step: float, horizon_s: float, control_dt: float, charge_steps: int = 0):
        self.per_step = check_number("termination charge per step", per_step, 0.0)  # finite, >= 0
        self.horizon_s, self.control_dt = float(horizon_s), float(control_dt)
        self.charge_steps = check_int("termination_charge_steps (0: every step left)", charge_steps, 0, 1e7)

    @staticmethod
    def per_step_charge(weights: Mapping[str, float], ranges: Mapping[str, tuple[float, float]]) -> float:
        """``max(0, -worst_step_reward(weights, ranges))``: what one non-terminating step can cost at worst."""
        return max(0.0, -worst_step_reward(weights, ranges))

    @classmethod
    def for_rewards(cls, rewards: RewardTerms, ranges: Mapping[str, tuple[float, float]], horizon_s: float,
                    control_dt: float, charge_steps: int = 0) -> TerminationCharge | None:
        """The charge of an env whose ``rewards`` have a ``termination`` term (None if they have none), its per-step
        charge from the weights of the other terms and their ``ranges`` (:meth:`per_step_charge`)."""
        if TERMINATION not in rewards.weights:
            return None
        return cls(cls.per_step_charge(rewards.weights, ranges), horizon_s, control_dt, charge_steps)

    def steps(self, t: float) -> float:
        """The steps a failure at time ``t`` is charged: those left to the horizon, at most ``charge_steps``."""
        n = float(remaining_steps(self.horizon_s, t, self.control_dt))
        return min(n, float(self.charge_steps)) if self.charge_steps else n

    def term(self, t: float, charged: bool) -> float:
        """The ``termination`` term of a step ending at time ``t``: ``per_step * steps(t)`` if ``charged``, else 0."""
        return self.per_step * self.steps(t) if charged else 0.0


def termination_weights(defaults: Mapping[str, float], termination_charge, termination_charge_steps) -> dict:
    """The env's default weights, with ``termination`` (-1) when ``termination_charge`` is on; validates the two
    kwargs (``termination_charge_steps`` needs the charge on)."""
    on = check_bool("termination_charge", termination_charge)
    steps = check_int("termination_charge_steps (0: every step left)", termination_charge_steps, 0, 1e7)
    if steps and not on:
        raise ValueError(f"termination_charge_steps={steps} needs termination_charge=True (the charge is off)")
    return {**defaults, TERMINATION: -1.0} if on else dict(defaults)
