"""Statistics of Table I: mean +- SEM, one-way repeated-measures ANOVA, post-hoc tests.

The paper analyses each metric with a repeated-measures ANOVA over the three
conditions (subjects as the repeated factor) and, where it is significant,
pairwise post-hoc comparisons. It does not name the post-hoc test; we use paired
t-tests with Holm's step-down correction, a common and conservative choice.

Beside the paper's uncorrected p-value each ANOVA carries the Greenhouse-Geisser
correction for non-sphericity (``gg_epsilon``), and post-hoc tests are marked "for
information only" where the corrected ANOVA is not significant. The units are the
subjects: the ANOVA runs on each subject's mean per condition, and the table's
``mean +- SEM`` is over those subject means (SD of subject means / sqrt(subjects));
the SEM over trials is kept beside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations

import numpy as np
from scipy import stats

ALPHA = 0.05  # the paper's significance threshold (its "*" is p <= 0.05)


def mean_sem(values) -> tuple[float, float]:
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan
    if x.size == 1:
        return float(x[0]), 0.0
    return float(x.mean()), float(x.std(ddof=1) / math.sqrt(x.size))


def sd(values) -> float:
    """Sample standard deviation (n - 1) of the finite values; NaN below two."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    return float(x.std(ddof=1)) if x.size >= 2 else math.nan


@dataclass(frozen=True)
class AnovaResult:
    f: float
    p: float
    df_effect: int
    df_error: int
    epsilon_gg: float = math.nan  # Greenhouse-Geisser epsilon, in [1/(k-1), 1]
    p_gg: float = math.nan  # p on F(eps (k-1), eps (k-1)(n-1))


def gg_epsilon(table: np.ndarray) -> float:
    """Greenhouse-Geisser epsilon of ``table[subject, condition]`` (Greenhouse & Geisser
    1959, from Box 1954).

    With S the k x k covariance of the conditions over subjects and D = C S C its
    double-centred form (C = I - J/k), eps = tr(D)^2 / ((k - 1) * sum(D_ij^2)). It is
    1 when the variances of all condition differences are equal (sphericity) and
    1/(k - 1) at worst. Two conditions have one difference, so eps = 1 by definition.
    NaN where it is undefined: fewer than 2 subjects, or no within-subject variance.
    """
    y = np.asarray(table, dtype=float)
    if y.ndim != 2 or y.shape[1] < 2:
        raise ValueError(f"gg_epsilon needs at least 2 conditions (got shape {y.shape})")
    n, k = y.shape
    if n < 2:
        return math.nan
    if k == 2:
        return 1.0
    s = np.cov(y, rowvar=False)
    c = np.eye(k) - 1.0 / k
    d = c @ s @ c
    spread = float(np.trace(d))  # the summed variance of the within-subject deviations
    if not spread > 1e-12 * max(float(np.trace(s)), 1e-300):
        return math.nan
    eps = spread**2 / ((k - 1) * float((d**2).sum()))
    return min(1.0, max(1.0 / (k - 1), eps))  # clip rounding outside the known bounds


def rm_anova(table: np.ndarray) -> AnovaResult:
    """One-way repeated-measures ANOVA on ``table[subject, condition]``.

    F = MS_condition / MS_error with the subject variance removed from the error
    term; df = (k - 1, (k - 1)(n - 1)). The Greenhouse-Geisser p-value uses the same F
    on both dfs times ``gg_epsilon(table)``.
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
    eps = gg_epsilon(y)
    p_gg = float(stats.f.sf(f, eps * df_c, eps * df_e)) if math.isfinite(eps) else math.nan
    return AnovaResult(float(f), float(stats.f.sf(f, df_c, df_e)), df_c, df_e, eps, p_gg)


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


def subject_table(trials: list[dict], key: str, modes: list[str]) -> tuple[list, np.ndarray]:
    """Each subject's mean of ``metrics[key]`` per mode: ``table[subject, mode]``, NaN
    where a subject has no trial with that mode."""
    subjects = sorted({t["spec"]["subject"] for t in trials})
    table = np.full((len(subjects), len(modes)), np.nan)
    row = {s: i for i, s in enumerate(subjects)}
    col = {m: j for j, m in enumerate(modes)}
    cells: dict[tuple[int, int], list[float]] = {}
    for t in trials:
        j = col.get(t["spec"]["mode"])
        if j is not None:
            cells.setdefault((row[t["spec"]["subject"]], j), []).append(t["metrics"][key])
    for (i, j), vals in cells.items():
        table[i, j] = float(np.mean(vals))
    return subjects, table


def no_anova_reason(n_subjects: int, n_modes: int) -> str:
    """Why a table of this size has no ANOVA ('' when it can have one)."""
    if n_modes < 2:
        return f"no ANOVA possible with {n_modes} system"
    if n_subjects < 2:
        return f"no ANOVA possible with {n_subjects} subject{'' if n_subjects == 1 else 's'}"
    return ""


def metric_entry(trials: list[dict], key: str, modes: list[str]) -> dict:
    """One row of Table I for ``metrics[key]``, as analysis.json keeps it.

    - ``by_mode``: mean +- SEM over trials (kept for older readers);
    - ``by_subject_mean``: mean +- SEM over subjects' means, the table's cells;
    - ``sd_subject_means`` / ``sd_trials``: the two spreads, per mode;
    - ``anova``: F, p, df and the Greenhouse-Geisser ``epsilon_gg``, ``p_gg``, ``df_gg``
      over the subjects who ran every mode; ``no_anova`` says why there is none;
    - ``posthoc`` and ``posthoc_information_only``: true where the corrected ANOVA is
      not significant at ALPHA (or undefined), so the pairs only describe.
    """
    _, table = subject_table(trials, key, modes)
    per_mode = {m: [t["metrics"][key] for t in trials if t["spec"]["mode"] == m] for m in modes}
    entry: dict = {
        "by_mode": {m: mean_sem(per_mode[m]) for m in modes},
        "by_subject_mean": {m: mean_sem(table[:, j]) for j, m in enumerate(modes)},
        "sd_subject_means": {m: sd(table[:, j]) for j, m in enumerate(modes)},
        "sd_trials": {m: sd(per_mode[m]) for m in modes},
        "n_subjects_by_mode": {m: int(np.isfinite(table[:, j]).sum()) for j, m in enumerate(modes)},
    }
    complete = table[np.isfinite(table).all(axis=1)]
    reason = no_anova_reason(len(complete), len(modes))
    if reason:
        entry["no_anova"] = reason
        return entry
    a = rm_anova(complete)
    entry["anova"] = {
        "F": a.f,
        "p": a.p,
        "df": [a.df_effect, a.df_error],
        "epsilon_gg": a.epsilon_gg,
        "p_gg": a.p_gg,
        "df_gg": [a.epsilon_gg * a.df_effect, a.epsilon_gg * a.df_error],
        "n_subjects": len(complete),
    }
    entry["posthoc"] = posthoc_paired(complete, [m.upper() for m in modes])
    entry["posthoc_information_only"] = not (a.p_gg <= ALPHA)  # NaN: not significant
    return entry


def analyse_metrics(trials: list[dict], keys: list[str], modes: list[str]) -> dict:
    """Table I for every metric key: ``{key: metric_entry(...)}``."""
    return {key: metric_entry(trials, key, modes) for key in keys}


def distance_over_time(trials: list[dict], modes: list[str]) -> dict[str, float]:
    """Per mode, mean distance / mean completion time over trials (m/s).

    Not the mean of each trial's distance / time (the average-speed metric): the
    ratio of means is what the paper's own distance and time rows imply, so it is
    the like-for-like comparison with them."""
    out = {}
    for m in modes:
        met = [t["metrics"] for t in trials if t["spec"]["mode"] == m]
        time_s = float(np.mean([x["completion_time_s"] for x in met])) if met else math.nan
        dist_m = float(np.mean([x["distance_m"] for x in met])) if met else math.nan
        out[m] = dist_m / time_s if time_s > 0 else math.nan
    return out
