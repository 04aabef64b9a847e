"""The statistics against hand-computed values and scipy's independent tests."""

import math

import numpy as np
import pytest
from scipy import stats

from services.study.stats import holm, mean_sem, posthoc_paired, rm_anova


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
