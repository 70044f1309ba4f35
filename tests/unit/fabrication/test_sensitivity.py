"""The sensitivity table's bands (experiments/sensitivity.py)."""

from embank.experiments.sensitivity import table_markdown


def _fig(concave, overall, hours):
    return {
        "concave, map [m]": concave,
        "overall, map [m]": overall,
        "machine hours": hours,
        "cut cells > 0": 0.5,
    }


def test_each_paper_figure_is_inside_or_outside_the_range_of_the_settings_means():
    rows = {
        "defaults": [_fig(0.020, 0.020, 5.0), _fig(0.022, 0.024, 7.0)],  # means 0.021 0.022 6
        "alpha_deg=25": [_fig(0.040, 0.030, 9.0)],
    }
    text = table_markdown(rows, command="cmd")
    assert "| defaults | 0.021 | 0.022 | 6.000 | 0.500 |" in text
    assert "| concave, map [m] | 0.038 | 0.021 - 0.040 | yes |" in text
    assert "| overall, map [m] | 0.056 | 0.022 - 0.030 | no |" in text
    assert "| machine hours | 6.0 | 6.000 - 9.000 | yes |" in text
