"""Analysis tables carry full precision: rounding belongs to what is printed for people."""

from __future__ import annotations

import numpy as np
from scipy import stats

from howwhy.studies.openlock import comparisons
from howwhy.studies.openlock.trials import final_value
from howwhy.studies.scout import alignment


def test_comparisons_keep_scipys_p_t_and_d_unrounded():
    rng = np.random.default_rng(3)
    a, b = rng.normal(10, 3, 25), rng.normal(11, 3, 25)
    result = comparisons.compare(a, b)
    expected = stats.ttest_ind(b, a)
    assert result["p"] == float(expected.pvalue) and result["t"] == float(expected.statistic)
    assert result["a"]["mean"] == float(a.mean()) and result["b"]["sd"] == float(b.std(ddof=1))
    welch = comparisons.compare(a, b, equal_var=False)
    assert welch["df"] == float(stats.ttest_ind(b, a, equal_var=False).df)
    # the printed line is where rounding happens
    line = comparisons.test_text(result)
    assert f"p = {result['p']:.3g}" in line and f"t(48) = {result['t']:.2f}" in line


def test_rl_curve_levels_are_not_rounded():
    assert final_value([1 / 3] * 20) == 1 / 3


def test_scout_study_tables_hold_full_precision():
    written = {}

    class Tables:
        def table(self, name, rows, reading, **_):
            written[name] = rows

    third = 1 / 3
    analysis = {
        "l2": {"proposal": [third] * 10},
        "l2_sd": {"proposal": [2 * third] * 10},
        "n": {"proposal": 3},
        "ttests": {"proposal vs explanation": [{"t": third, "p": 0.123456789}] * 10},
        "score": {"proposal": 55.123456789},
        "value_error": {"proposal": third},
        "behavior_accuracy": {"proposal": third},
        "satisfaction": {"proposal": third},
        "rounds": {"proposal": 12.5},
    }
    alignment._write_tables(Tables(), analysis)
    assert written["l2_by_decile"][0]["l2_mean"] == third
    assert written["l2_by_decile"][0]["l2_sd"] == 2 * third
    assert written["ttests"][0]["p"] == 0.123456789
    assert written["measures"][0]["score"] == 55.123456789
