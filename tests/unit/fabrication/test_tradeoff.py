import math

import numpy as np
import pytest

from embank.experiments.run import ExperimentError
from embank.experiments.tradeoff import (
    gathered_tradeoff_rows,
    parse_setting,
    setting_label,
    tradeoff_markdown,
    tradeoff_png,
    tradeoff_summary,
)


def _row(setting, seed, hours, mean_map, p95_map, cycles=100):
    return dict(
        setting=setting,
        policy="paper" if setting == "paper" else "lookahead",
        seed=seed,
        machine_hours=hours,
        mean_error_map_m=mean_map,
        p95_abs_error_map_m=p95_map,
        cycles=cycles,
    )


def _rows():
    return [
        _row("paper", 0, 4.0, 0.030, 0.090),
        _row("paper", 1, 6.0, 0.040, 0.110),
        _row("defaults", 0, 3.0, 0.030, 0.100),
        _row("defaults", 1, 3.5, 0.030, 0.100),
        _row("theta_plus_m=0.06", 0, 3.0, 0.034, 0.100, cycles=80),
        _row("theta_plus_m=0.06", 1, 3.0, 0.034, 0.100, cycles=90),
    ]


def test_parse_setting_reads_name_value_pairs_and_empty_is_the_defaults():
    assert parse_setting("theta_plus_m=0.05, theta_minus_m=-0.03") == (
        ("theta_plus_m", 0.05),
        ("theta_minus_m", -0.03),
    )
    assert parse_setting("") == ()
    assert setting_label(()) == "defaults"
    assert setting_label((("theta_plus_m", 0.05), ("theta_minus_m", -0.03))) == (
        "theta_plus_m=0.05, theta_minus_m=-0.03"
    )


@pytest.mark.parametrize(
    "text, message",
    [("theta_plus_m", "NAME=VALUE"), ("=1", "NAME=VALUE"), ("theta_plus_m=x", "'x' is not")],
)
def test_parse_setting_names_the_bad_item(text, message):
    with pytest.raises(ExperimentError, match=message):
        parse_setting(text)


def test_summary_is_per_setting_against_the_baseline():
    stats = tradeoff_summary(_rows())
    assert [s.setting for s in stats] == ["paper", "defaults", "theta_plus_m=0.06"]
    base, default, wide = stats
    assert base.hours_mean == 5.0 and base.hours_sd == pytest.approx(math.sqrt(2.0))
    assert base.mean_map_m == pytest.approx(0.035) and base.p95_map_m == pytest.approx(0.1)
    # 3.25 h against 5 h: 35 % fewer, mean error lower, p95 equal: the target is met.
    assert default.saving == pytest.approx(0.35) and default.met
    # 40 % fewer hours, the mean error 0.034 below 0.035 and the p95 equal: met.
    assert wide.saving == pytest.approx(0.4) and wide.met and wide.cycles == 85


def test_a_higher_p95_or_too_few_hours_saved_fails_the_target():
    rows = _rows()
    rows[2]["p95_abs_error_map_m"] = 0.2  # defaults: p95 0.15 against 0.10
    rows[4]["machine_hours"] = rows[5]["machine_hours"] = 4.0  # 20 % fewer only
    _, default, wide = tradeoff_summary(rows)
    assert not default.met and not wide.met
    assert wide.saving == pytest.approx(0.2)


def test_the_rows_must_start_with_the_baseline():
    with pytest.raises(ExperimentError, match="start with the baseline 'paper'"):
        tradeoff_summary(_rows()[2:])


def test_markdown_has_one_line_per_setting_with_the_verdict():
    text = tradeoff_markdown(_rows(), experiment="s-curve", policy="lookahead", command="c")
    assert "seeds 0-1 (the tuning seeds), made by `c`" in text
    assert "| paper | 5.00 ± 1.41 | - | 0.0350 | 0.1000 | 100 | - |" in text
    assert "| defaults | 3.25 ± 0.35 | 35% | 0.0300 | 0.1000 | 100 | yes |" in text


def test_png_is_written(tmp_path):
    from PIL import Image

    path = tradeoff_png(_rows(), tmp_path / "t.png", experiment="s-curve", policy="lookahead")
    image = np.asarray(Image.open(path))
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and image.shape[1] > 500


def _report(policy, seed, setting=None, hours=5.0):
    report = {
        "policy": policy,
        "seed": seed,
        "mean_error_m": 0.03,
        "p95_abs_error_m": 0.09,
        "mean_error_map_m": 0.035,
        "p95_abs_error_map_m": 0.1,
        "mean_error_by_line_part_map_m": {},
        "mean_error_by_line_part_m": {},
        "machine_hours": {"total": hours},
        "cycles": 200,
        "driving_m": 1.0,
        "cut_m3": 2.0,
        "wall_time_s": 0.5,
    }
    if setting is not None:
        report["setting"] = setting
    return report


def test_gathered_rows_keep_the_seeds_every_setting_has_baseline_first():
    reports = [
        _report("lookahead", 1, "theta_plus_m=0.06"),
        _report("lookahead", 0, "defaults"),
        _report("paper", 2),
        _report("lookahead", 0, "theta_plus_m=0.06"),
        _report("paper", 0),
        _report("lookahead", 1, "defaults"),
        _report("paper", 1, hours=6.0),
        _report("paper", 1, hours=6.0),  # the same run given twice is kept once
    ]
    rows = gathered_tradeoff_rows(reports)
    assert [(r["setting"], r["seed"]) for r in rows] == [
        ("paper", 0),
        ("paper", 1),
        ("defaults", 0),
        ("defaults", 1),
        ("theta_plus_m=0.06", 0),
        ("theta_plus_m=0.06", 1),
    ]
    assert tradeoff_summary(rows)[0].hours_mean == 5.5


def test_gathering_refuses_an_untagged_policy_run_and_a_missing_baseline():
    with pytest.raises(ExperimentError, match="lookahead seed 0: a run of the policy needs"):
        gathered_tradeoff_rows([_report("paper", 0), _report("lookahead", 0)])
    with pytest.raises(ExperimentError, match="no run of the baseline 'paper'"):
        gathered_tradeoff_rows([_report("lookahead", 0, "defaults")])
    with pytest.raises(ExperimentError, match="no seed is run by every setting"):
        gathered_tradeoff_rows([_report("paper", 0), _report("lookahead", 1, "defaults")])
