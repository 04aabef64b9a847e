"""The statistics against hand-computed values and scipy's independent tests."""

import math

import numpy as np
import pytest
from scipy import stats

from services.study.stats import (
    ALPHA,
    distance_over_time,
    gg_epsilon,
    holm,
    mean_sem,
    metric_entry,
    posthoc_paired,
    rm_anova,
    sd,
)


def test_mean_sem():
    m, s = mean_sem([1.0, 2.0, 3.0, 4.0])
    assert m == 2.5 and s == pytest.approx(np.std([1, 2, 3, 4], ddof=1) / 2)
    assert mean_sem([5.0]) == (5.0, 0.0)
    assert all(math.isnan(v) for v in mean_sem([]))


def test_rm_anova_hand_computed():
    # 3 subjects x 3 conditions; worked by hand:
    # grand mean 5; SS_cond = 3*((4-5)^2+(5-5)^2+(6-5)^2) = 6
    # SS_subj = 3*((3-5)^2+(5-5)^2+(7-5)^2) = 24; SS_total = 32 -> SS_err = 2
    y = np.array([[2.0, 3.0, 4.0], [4.0, 5.0, 6.0], [6.0, 7.0, 8.0]])
    y[0] += [0.0, 0.5, -0.5]
    y[1] += [0.0, -0.5, 0.5]
    r = rm_anova(y)
    grand = y.mean()
    ss_cond = 3 * ((y.mean(0) - grand) ** 2).sum()
    ss_subj = 3 * ((y.mean(1) - grand) ** 2).sum()
    ss_err = ((y - grand) ** 2).sum() - ss_cond - ss_subj
    assert r.df_effect == 2 and r.df_error == 4
    assert r.f == pytest.approx((ss_cond / 2) / (ss_err / 4))
    assert r.p == pytest.approx(stats.f.sf(r.f, 2, 4))


def test_rm_anova_two_conditions_equals_paired_t_squared():
    rng = np.random.default_rng(3)
    y = rng.normal(size=(10, 2)) + [0.0, 0.7]
    t = stats.ttest_rel(y[:, 0], y[:, 1])
    r = rm_anova(y)
    assert r.f == pytest.approx(t.statistic**2)
    assert r.p == pytest.approx(t.pvalue)


def test_rm_anova_rejects_bad_tables():
    with pytest.raises(ValueError):
        rm_anova(np.ones((1, 3)))
    with pytest.raises(ValueError):
        rm_anova(np.array([[1.0, np.nan], [2.0, 3.0]]))


def test_holm():
    adj = holm({"a": 0.01, "b": 0.04, "c": 0.03})
    assert adj["a"] == pytest.approx(0.03)
    assert adj["c"] == pytest.approx(0.06)
    assert adj["b"] == pytest.approx(0.06)  # monotone: never below the previous step


def test_posthoc_names_and_range():
    rng = np.random.default_rng(0)
    y = rng.normal(size=(8, 3)) + [0.0, 0.0, 2.0]
    p = posthoc_paired(y, ["AMGPF", "GPF", "LH"])
    assert set(p) == {"AMGPF v. GPF", "AMGPF v. LH", "GPF v. LH"}
    assert all(0.0 <= v <= 1.0 for v in p.values())
    assert p["AMGPF v. LH"] < 0.05 and p["AMGPF v. GPF"] > 0.05


def test_degenerate_tables_give_undefined_not_significant():
    y = np.array([[1.0, 2.0, 3.0], [2.0, 3.0, 4.0]])  # every subject shifted alike
    assert math.isnan(rm_anova(y).p)
    p = posthoc_paired(y, ["A", "B", "C"])
    assert all(math.isnan(v) for v in p.values())
    same = posthoc_paired(np.ones((3, 2)), ["A", "B"])
    assert same["A v. B"] == 1.0


# Field, A. (2009). Discovering Statistics Using SPSS, 3rd ed., ch. 13 ("Bushtucker
# trial"): 8 people, time to retch for 4 foods. SPSS gives F(3, 21) = 3.79, p = .026,
# Greenhouse-Geisser epsilon = .533 and the corrected p = .063 (Huynh-Feldt .666).
BUSHTUCKER = np.array(
    [
        [8, 7, 1, 6],
        [9, 5, 2, 5],
        [6, 2, 3, 8],
        [5, 3, 1, 9],
        [8, 4, 5, 8],
        [7, 5, 6, 7],
        [10, 2, 7, 2],
        [12, 6, 8, 1],
    ],
    dtype=float,
)


def test_greenhouse_geisser_textbook_example():
    r = rm_anova(BUSHTUCKER)
    assert (r.df_effect, r.df_error) == (3, 21)
    assert round(r.f, 2) == 3.79 and round(r.p, 3) == 0.026
    assert round(r.epsilon_gg, 3) == 0.533 == round(gg_epsilon(BUSHTUCKER), 3)
    assert round(r.p_gg, 3) == 0.063


def _epsilon_by_contrasts(y: np.ndarray) -> float:
    """Box's form: eigenvalues of the covariance of k - 1 orthonormal contrasts."""
    k = y.shape[1]
    # Helmert contrasts, each row orthogonal to the constant and normalised
    h = np.zeros((k - 1, k))
    for i in range(1, k):
        h[i - 1, :i] = 1.0
        h[i - 1, i] = -float(i)
        h[i - 1] /= np.linalg.norm(h[i - 1])
    lam = np.linalg.eigvalsh(h @ np.cov(y, rowvar=False) @ h.T)
    return float(lam.sum() ** 2 / ((k - 1) * (lam**2).sum()))


def test_greenhouse_geisser_matches_second_form_and_corrects_p():
    rng = np.random.default_rng(11)
    for k in (3, 4, 5):
        # unequal variances of the differences: sphericity broken on purpose
        y = rng.normal(size=(12, k)) * np.linspace(0.5, 3.0, k) + rng.normal(size=(12, 1))
        y += np.linspace(0.0, 2.5, k)  # an effect, so F is well above 1
        r = rm_anova(y)
        assert r.epsilon_gg == pytest.approx(_epsilon_by_contrasts(y), rel=1e-10)
        assert 1 / (k - 1) <= r.epsilon_gg < 1
        eps = r.epsilon_gg
        assert r.p_gg == pytest.approx(stats.f.sf(r.f, eps * (k - 1), eps * (k - 1) * 11))
        assert r.f > 3 and r.p_gg > r.p  # fewer effective df: less significant (F > 1)


def test_greenhouse_geisser_degenerate_cases():
    rng = np.random.default_rng(5)
    two = rng.normal(size=(6, 2))
    r = rm_anova(two)
    assert r.epsilon_gg == 1.0 and r.p_gg == pytest.approx(r.p)  # one difference: spherical
    # 2 subjects, 3 conditions: the covariance has rank 1, eps at its bound 1/(k-1)
    assert gg_epsilon(np.array([[1.0, 2.0, 4.0], [2.0, 2.5, 3.0]])) == pytest.approx(0.5)
    assert math.isnan(gg_epsilon(np.ones((1, 3))))  # one subject: no covariance
    assert math.isnan(gg_epsilon(np.array([[1.0, 2.0, 3.0], [2.0, 3.0, 4.0]])))  # no spread
    flat = rm_anova(np.array([[1.0, 2.0, 3.0], [2.0, 3.0, 4.0]]))
    assert math.isnan(flat.p) and math.isnan(flat.p_gg)
    with pytest.raises(ValueError):
        gg_epsilon(np.ones((4, 1)))


def test_sd():
    assert sd([1.0, 2.0, 3.0, 4.0]) == pytest.approx(math.sqrt(5 / 3))
    assert math.isnan(sd([2.0])) and math.isnan(sd([]))


def _trial(subject: int, mode: str, time_s: float, dist_m: float = 50.0) -> dict:
    return {
        "spec": {"subject": subject, "mode": mode},
        "metrics": {"completion_time_s": time_s, "distance_m": dist_m},
    }


def _rows(times: dict) -> list[dict]:
    """Trial rows from {(subject, mode): [time, ...]}."""
    return [_trial(s, m, v) for (s, m), vals in times.items() for v in vals]


# 3 subjects x 2 modes, 2 trials each; subject means: a = 10, 20, 30; b = 12, 21, 36
TIMES = {
    (1, "a"): [9.0, 11.0],
    (2, "a"): [18.0, 22.0],
    (3, "a"): [30.0, 30.0],
    (1, "b"): [12.0, 12.0],
    (2, "b"): [20.0, 22.0],
    (3, "b"): [34.0, 38.0],
}


def test_metric_entry_by_hand():
    e = metric_entry(_rows(TIMES), "completion_time_s", ["a", "b"])
    # subject means of a: 10, 20, 30 -> mean 20, SD 10, SEM 10 / sqrt(3)
    assert e["by_subject_mean"]["a"] == pytest.approx((20.0, 10.0 / math.sqrt(3)))
    assert e["sd_subject_means"]["a"] == pytest.approx(10.0)
    # over the six a-trials, deviations -11, -9, -2, 2, 10, 10: SD = sqrt(410 / 5)
    assert e["sd_trials"]["a"] == pytest.approx(math.sqrt(410 / 5))
    assert e["by_mode"]["a"] == pytest.approx((20.0, math.sqrt(410 / 5) / math.sqrt(6)))
    # b - a per subject: 2, 1, 6 -> paired t on 3 subjects, and F = t^2 for two modes
    t = stats.ttest_rel([12.0, 21.0, 36.0], [10.0, 20.0, 30.0])
    assert e["anova"]["F"] == pytest.approx(t.statistic**2)
    assert e["anova"]["p"] == pytest.approx(t.pvalue)
    assert e["anova"]["epsilon_gg"] == 1.0 and e["anova"]["p_gg"] == pytest.approx(t.pvalue)
    assert e["anova"]["df"] == [1, 2] and e["anova"]["n_subjects"] == 3
    assert e["posthoc"]["A v. B"] == pytest.approx(t.pvalue)
    assert t.pvalue > ALPHA and e["posthoc_information_only"] is True


def test_metric_entry_marks_posthoc_by_the_corrected_anova():
    rng = np.random.default_rng(2)
    rows = [
        _trial(s, m, 100.0 + 10 * s + shift + rng.normal())
        for s in range(1, 9)
        for m, shift in (("a", 0.0), ("b", 5.0), ("c", 12.0))
        for _ in range(2)
    ]
    e = metric_entry(rows, "completion_time_s", ["a", "b", "c"])
    assert e["anova"]["p_gg"] < ALPHA and e["posthoc_information_only"] is False
    eps = e["anova"]["epsilon_gg"]
    assert e["anova"]["df_gg"] == pytest.approx([2 * eps, 14 * eps])


def test_metric_entry_without_anova():
    one = {k: v for k, v in TIMES.items() if k[0] == 1}
    e = metric_entry(_rows(one), "completion_time_s", ["a", "b"])
    assert e["no_anova"] == "no ANOVA possible with 1 subject" and "anova" not in e
    assert e["by_subject_mean"]["a"] == (10.0, 0.0)
    assert math.isnan(e["sd_subject_means"]["a"]) and e["sd_trials"]["a"] == pytest.approx(
        math.sqrt(2)
    )
    e = metric_entry(_rows(TIMES), "completion_time_s", ["a"])
    assert e["no_anova"] == "no ANOVA possible with 1 system"
    # subject 3 without mode b: left out of the ANOVA, kept in the means of a
    part = {k: v for k, v in TIMES.items() if k != (3, "b")}
    e = metric_entry(_rows(part), "completion_time_s", ["a", "b"])
    assert e["anova"]["n_subjects"] == 2 and e["n_subjects_by_mode"] == {"a": 3, "b": 2}
    assert e["by_subject_mean"]["a"][0] == pytest.approx(20.0)


def test_distance_over_time_is_a_ratio_of_means():
    rows = [_trial(1, "a", 100.0, 40.0), _trial(2, "a", 300.0, 80.0)]
    # mean distance 60 over mean time 200 = 0.3; the mean of the ratios would be 0.333
    assert distance_over_time(rows, ["a", "b"])["a"] == pytest.approx(0.3)
    assert math.isnan(distance_over_time(rows, ["a", "b"])["b"])


def test_rm_anova_matches_an_ols_fit():
    """F from two least-squares fits (subject + condition dummies v. subject only)."""
    rng = np.random.default_rng(8)
    n, k = 7, 3
    y = rng.normal(size=(n, k)) + rng.normal(size=(n, 1)) * 3 + [0.0, 0.4, 1.1]
    subj = np.repeat(np.eye(n), k, axis=0)
    cond = np.tile(np.eye(k)[:, 1:], (n, 1))
    obs = y.reshape(-1)

    def rss(x):
        beta, *_ = np.linalg.lstsq(x, obs, rcond=None)
        return float(((obs - x @ beta) ** 2).sum())

    full, reduced = rss(np.hstack([subj, cond])), rss(subj)
    df_e = (n - 1) * (k - 1)
    f = ((reduced - full) / (k - 1)) / (full / df_e)
    r = rm_anova(y)
    assert r.f == pytest.approx(f, rel=1e-10) and r.df_error == df_e
