"""Statistics of Table I: mean +- SEM, one-way repeated-measures ANOVA, post-hoc tests.

The paper analyses each metric with a repeated-measures ANOVA over the three
conditions (subjects as the repeated factor) and, where it is significant,
pairwise post-hoc comparisons. It does not name the post-hoc test; we use paired
t-tests with Holm's step-down correction, a common and conservative choice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations

import numpy as np
from scipy import stats


def mean_sem(values) -> tuple[float, float]:
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan
    if x.size == 1:
        return float(x[0]), 0.0
    return float(x.mean()), float(x.std(ddof=1) / math.sqrt(x.size))


@dataclass(frozen=True)
class AnovaResult:
    f: float
    p: float
    df_effect: int
    df_error: int


def rm_anova(table: np.ndarray) -> AnovaResult:
    """One-way repeated-measures ANOVA on ``table[subject, condition]``.

    F = MS_condition / MS_error with the subject variance removed from the error
    term; df = (k - 1, (k - 1)(n - 1)).
    """
    y = np.asarray(table, dtype=float)
    if y.ndim != 2 or y.shape[0] < 2 or y.shape[1] < 2:
        raise ValueError(f"rm_anova needs at least 2 subjects x 2 conditions (got {y.shape})")
    if not np.isfinite(y).all():
        raise ValueError("rm_anova: the table has missing or non-finite values")
    n, k = y.shape
    grand = y.mean()
    ss_cond = n * ((y.mean(axis=0) - grand) ** 2).sum()
    ss_subj = k * ((y.mean(axis=1) - grand) ** 2).sum()
    ss_total = ((y - grand) ** 2).sum()
    ss_err = ss_total - ss_cond - ss_subj
    df_c, df_e = k - 1, (k - 1) * (n - 1)
    if ss_err <= 1e-12 * max(ss_total, 1e-300):
        # no within-subject variance: the F ratio is undefined, not "infinitely significant"
        return AnovaResult(math.nan, math.nan, df_c, df_e)
    f = (ss_cond / df_c) / (ss_err / df_e)
    return AnovaResult(float(f), float(stats.f.sf(f, df_c, df_e)), df_c, df_e)


def holm(pvalues: dict) -> dict:
    """Holm-Bonferroni adjusted p-values for a dict of raw p-values."""
    items = sorted(pvalues.items(), key=lambda kv: (math.isnan(kv[1]), kv[1]))
    m = len(items)
    out, running = {}, 0.0
    for rank, (name, p) in enumerate(items):
        if math.isnan(p):
            out[name] = math.nan
            continue
        running = max(running, min(1.0, (m - rank) * p))
        out[name] = running
    return out


def posthoc_paired(table: np.ndarray, names: list[str]) -> dict[str, float]:
    """Holm-corrected paired t-test p-values for every pair of conditions."""
    y = np.asarray(table, dtype=float)
    raw = {}
    for a, b in combinations(range(y.shape[1]), 2):
        d = y[:, a] - y[:, b]
        if np.allclose(d, d[0]):
            # identical differences: the t statistic is undefined (0/0 or x/0)
            raw[f"{names[a]} v. {names[b]}"] = 1.0 if abs(d[0]) < 1e-12 else math.nan
        else:
            raw[f"{names[a]} v. {names[b]}"] = float(stats.ttest_rel(y[:, a], y[:, b]).pvalue)
    return holm(raw)


def stars(p: float) -> str:
    if not math.isfinite(p):
        return ""
    return "***" if p <= 0.001 else "**" if p <= 0.01 else "*" if p <= 0.05 else ""
