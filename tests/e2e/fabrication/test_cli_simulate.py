"""`embank simulate` end to end: real experiment, real files, a few cycles only."""

import json

import pytest

from embank.cli import main


def test_simulate_writes_report_and_pictures(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(
        [
            "simulate",
            "s-curve",
            "--policy",
            "lookahead",
            "--seed",
            "2",
            "--max-cycles",
            "6",
            "--no-progress",
            "-o",
            str(out),
        ]
    )
    assert code == 0
    report = json.loads((out / "report.json").read_text())
    for key in (
        "mean_error_m",
        "mean_error_by_part_m",
        "p95_abs_error_m",
        "cut_m3",
        "fill_m3",
        "lost_m3",
        "cycles",
        "machine_hours",
        "driving_m",
        "mean_error_map_m",
        "p95_abs_error_map_m",
        "mean_error_by_line_part_map_m",
    ):
        assert key in report
    # the paper's S-curve: a concave first part and a convex second part, both measured
    assert set(report["mean_error_by_line_part_map_m"]) >= {"concave", "convex"}
    assert set(report["errors"]) == {"true_ground", "machine_map"}
    assert report["cycles"] == 6 and report["policy"] == "lookahead"
    assert set(report["mean_error_by_part_m"]) >= {"swale", "front_face"}
    assert report["fill_m3"] == pytest.approx(
        1.05 * (report["cut_m3"] - report["lost_m3"]), rel=0.05
    )
    for name in ("error_map.png", "error_histogram.png", "snapshots.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    printed = capsys.readouterr().out
    assert "mean error" in printed
    # Fig. 16's sign pattern: shares of cut cells left high and fill cells left low
    sign = report["sign_pattern"]["true_ground"]
    assert sign["cut_cells"] > 0 and sign["fill_cells"] > 0
    assert 0.0 <= sign["cut_positive_share"] <= 1.0
    assert report["error_causes"] == "all"
    assert (
        f"sign pattern (Fig. 16; error causes all): {sign['cut_positive_share']:.0%} of "
        f"{sign['cut_cells']} cut cells above the design"
    ) in printed


@pytest.mark.parametrize(
    "argv, message",
    [
        (["simulate", "s-curve", "--policy", "greedy", "-o", "x"], "--policy"),
        (["simulate", "s-curve", "--work-zone", "anywhere", "-o", "x"], "--work-zone"),
        (["simulate", "s-curve"], "-o OUTDIR"),
        (["simulate", "compare", "--seeds", "0"], "--seeds"),
        (["simulate", "compare", "--first-seed", "-1"], "--first-seed"),
        (["simulate", "compare", "--jobs", "0"], "--jobs"),
        (["simulate", "compare", "--from-runs", "nowhere"], "no such file or folder: nowhere"),
        (["simulate", "s-curve", "--jobs", "2", "-o", "x"], "--jobs is for 'compare'"),
        (["simulate", "tradeoff"], "tradeoff needs at least one --setting"),
        (["simulate", "tradeoff", "--setting", "theta=1"], "lookahead has no parameter 'theta'"),
        (["simulate", "tradeoff", "--setting", "theta_plus_m"], "--setting: a setting is"),
        (["simulate", "tradeoff", "--setting", "", "--policy", "paper"], "not 'paper'"),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert message in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def _without_wall_time(text: str) -> list[str]:
    """The table's lines with the last column (wall time, the one figure a run does not
    fix) cut off."""
    return [line.rsplit("|", 2)[0] if line.startswith("|") else line for line in text.split("\n")]


@pytest.mark.timeout(900)  # eight short runs and two process pools, on a shared machine
def test_compare_in_two_processes_gives_the_serial_table(tmp_path, capsys):
    """--jobs 2 runs the seeds in worker processes and gathers them in seed order: the
    same table, the same per-run reports, as --jobs 1 (two cycles of the s-curve per run)."""
    outs = {}
    for jobs in (1, 2):
        out = tmp_path / f"jobs{jobs}"
        argv = ["simulate", "compare", "--compare-experiment", "s-curve", "--first-seed", "3"]
        argv += ["--seeds", "2", "--max-cycles", "2", "--jobs", str(jobs), "-o", str(out)]
        assert main(argv) == 0
        outs[jobs] = out
    printed = capsys.readouterr().out
    assert printed.count("paper     seed 3:") == 2 and printed.count("lookahead seed 4:") == 2
    tables = {j: (o / "compare.md").read_text() for j, o in outs.items()}
    assert _without_wall_time(tables[1]) == _without_wall_time(tables[2])
    runs = {j: json.loads((o / "compare.json").read_text())["runs"] for j, o in outs.items()}
    order = [(r["policy"], r["seed"]) for r in runs[2]]
    assert order == [("paper", 3), ("paper", 4), ("lookahead", 3), ("lookahead", 4)]
    for serial, parallel in zip(runs[1], runs[2], strict=True):
        serial.pop("wall_time_s"), parallel.pop("wall_time_s")
        assert json.dumps(serial, sort_keys=True) == json.dumps(parallel, sort_keys=True)
        assert serial["cycles"] == 2
    names = sorted(p.name for p in (outs[2] / "runs").iterdir())
    assert names == [
        "lookahead-seed3.json",
        "lookahead-seed4.json",
        "paper-seed3.json",
        "paper-seed4.json",
    ]
    kept = json.loads((outs[2] / "runs" / "paper-seed4.json").read_text())
    assert kept["mean_error_map_m"] == runs[1][1]["mean_error_map_m"]

    # The same runs gathered from their reports make the same table, to the character.
    assert main(["simulate", "compare", "--from-runs", str(outs[2] / "runs")]) == 0
    gathered = capsys.readouterr().out
    assert gathered.rstrip("\n") == tables[2].rstrip("\n")
    assert "--first-seed 3 --seeds 2" in gathered
    # Split ranges (here the serial run's seed-4 reports with the parallel run's seed-3
    # ones) gather into the one table; a run given twice must agree with itself.
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    for name in ("paper-seed3.json", "lookahead-seed3.json"):
        (mixed / name).write_bytes((outs[2] / "runs" / name).read_bytes())
    for name in ("paper-seed4.json", "lookahead-seed4.json"):
        (mixed / name).write_bytes((outs[1] / "runs" / name).read_bytes())
    assert main(["simulate", "compare", "--from-runs", str(mixed), "-o", str(tmp_path / "g")]) == 0
    assert _without_wall_time((tmp_path / "g" / "compare.md").read_text()) == _without_wall_time(
        tables[1]
    )
    capsys.readouterr()
    kept["cycles"] += 1
    (tmp_path / "other.json").write_text(json.dumps(kept))
    argv = ["simulate", "compare", "--from-runs", str(mixed), str(tmp_path / "other.json")]
    assert main(argv) == 2
    assert "paper seed 4 is given twice with other figures" in capsys.readouterr().err


def test_tradeoff_runs_the_baseline_and_each_setting_with_its_parameters(tmp_path, capsys):
    """Two cycles of the corner per run: the baseline, the defaults and one other setting,
    each run's report keeping the parameters the policy used."""
    out = tmp_path / "t"
    argv = ["simulate", "tradeoff", "--compare-experiment", "corner", "--seeds", "1"]
    argv += ["--setting", "", "--setting", "theta_plus_m=0.06,theta_minus_m=-0.04"]
    assert main([*argv, "--max-cycles", "2", "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| paper |" in printed and "| defaults |" in printed
    assert "| theta_plus_m=0.06, theta_minus_m=-0.04 |" in printed
    assert "seeds 0-0 (the tuning seeds)" in printed
    names = sorted(p.name for p in (out / "runs").iterdir())
    assert names == [
        "lookahead-defaults-seed0.json",
        "lookahead-theta_plus_m_0.06_theta_minus_m_-0.04-seed0.json",
        "paper-seed0.json",
    ]
    other = json.loads((out / "runs" / names[1]).read_text())["policy_parameters"]
    default = json.loads((out / "runs" / names[0]).read_text())["policy_parameters"]
    assert (other["theta_plus_m"], other["theta_minus_m"]) == (0.06, -0.04)
    assert (default["theta_plus_m"], default["theta_minus_m"]) == (0.04, -0.02)
    rows = json.loads((out / "tradeoff.json").read_text())["runs"]
    assert [r["setting"] for r in rows] == [
        "paper",
        "defaults",
        "theta_plus_m=0.06, theta_minus_m=-0.04",
    ]
    assert [r["cycles"] for r in rows] == [2, 2, 2]
    assert (out / "tradeoff.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The kept runs gathered again give the same table (the command line aside).
    assert main(["simulate", "tradeoff", "--from-runs", str(out / "runs")]) == 0
    gathered = capsys.readouterr().out
    table = (out / "tradeoff.md").read_text()
    assert gathered.split("\n")[1:] == table.rstrip("\n").split("\n")[1:] + [""]
    assert "made by `embank simulate tradeoff --from-runs ... (seeds 0: " in gathered
