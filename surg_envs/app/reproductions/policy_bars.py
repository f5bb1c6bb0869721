"""The bar chart of a policy comparison: one group of bars per condition, one bar per policy (mean ± std over
episodes), for the heart reproductions' figures."""

from __future__ import annotations


def bar_panel(ax, rows, group_key: str, metric: str, label: str) -> None:
    """Draw ``rows`` (dicts with ``group_key``, ``policy`` and ``aggregate[metric]`` = ``{mean, std}``) as grouped
    bars on ``ax``; a row without the metric draws no bar."""
    import numpy as np

    groups = list(dict.fromkeys(r[group_key] for r in rows))
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    width = 0.8 / max(1, len(policies))
    for j, name in enumerate(policies):
        means, stds = [], []
        for g in groups:
            a = next((r["aggregate"].get(metric) for r in rows if r[group_key] == g and r["policy"] == name), None)
            means.append(a["mean"] if a and "mean" in a else np.nan)
            stds.append(a.get("std", 0.0) if a and "mean" in a else 0.0)
        ax.bar(np.arange(len(groups)) + (j - (len(policies) - 1) / 2) * width, means, width, yerr=stds,
               label=name, capsize=2)
    ax.set_xticks(np.arange(len(groups)))
    ax.set_xticklabels(groups, fontsize=8)
    ax.set_ylabel(label)
    ax.legend(fontsize=8)
