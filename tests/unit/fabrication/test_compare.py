import pytest

from embank.experiments.compare import row_of, summary, table_markdown


def _row(policy, seed, hours, mean_map, p95_map):
    return dict(
        policy=policy,
        seed=seed,
        mean_error_m=mean_map - 0.002,
        p95_abs_error_m=p95_map,
        mean_error_map_m=mean_map,
        p95_abs_error_map_m=p95_map,
        concave_map_m=0.02,
        convex_map_m=0.03,
        machine_hours=hours,
        cycles=100,
        driving_m=10.0,
        wall_time_s=1.0,
    )


def _rows(look_p95=0.1):
    return [
        _row("paper", 10, 4.0, 0.02, 0.1),
        _row("paper", 11, 5.0, 0.03, 0.1),
        _row("lookahead", 10, 3.0, 0.02, look_p95),
        _row("lookahead", 11, 3.0, 0.02, look_p95),
    ]


def test_summary_is_mean_and_sample_spread():
    st = summary(_rows())
    assert st["paper"].figures["machine_hours"] == pytest.approx((4.5, 0.7071067811865476))
    assert st["lookahead"].figures["mean_error_map_m"] == pytest.approx((0.02, 0.0))
    assert st["paper"].runs == 2


def test_table_names_command_seeds_and_the_verdict():
    text = table_markdown(_rows(), experiment="s-curve", command="embank simulate compare")
    assert "`embank simulate compare`" in text and "seeds 10-11" in text
    assert "| paper | 4.50 ± 0.71 | 0.0250 ± 0.0071 |" in text
    assert "`lookahead` uses 33% fewer machine hours than `paper`" in text
    assert "Target (>= 30 % fewer hours at an equal or lower mean and p95): met." in text


def test_a_higher_p95_fails_the_target():
    text = table_markdown(_rows(look_p95=0.2), experiment="s-curve", command="c")
    assert "0.2000 m against 0.1000 m (higher)" in text
    assert ": not met." in text


def test_row_of_reads_the_report_and_keeps_missing_line_parts_nan():
    report = {
        "policy": "paper",
        "seed": 12,
        "mean_error_m": 0.02,
        "p95_abs_error_m": 0.05,
        "mean_error_map_m": 0.025,
        "p95_abs_error_map_m": 0.06,
        "mean_error_by_line_part_map_m": {"concave": 0.03},
        "mean_error_by_line_part_m": {},
        "machine_hours": {"total": 3.5},
        "cycles": 7,
        "driving_m": 1.0,
        "cut_m3": 2.0,
        "wall_time_s": 0.5,
    }
    row = row_of(report)
    assert row["concave_map_m"] == 0.03 and row["machine_hours"] == 3.5
    assert row["convex_map_m"] != row["convex_map_m"]  # NaN
