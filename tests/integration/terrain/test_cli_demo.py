from embank.cli import main
from terrain.io import read_map, read_points


def test_demo_writes_survey_map_and_picture(tmp_path, capsys):
    out = tmp_path / "demo"
    assert (
        main(
            ["demo", "--out", str(out), "--points", "150000", "--resolution", "0.5", "--seed", "3"]
        )
        == 0
    )
    printed = capsys.readouterr().out
    for name in ("survey.laz", "survey.tif", "survey.png"):
        assert str(out / name) in printed
    assert (out / "survey.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert read_points(out / "survey.laz").xyz_m.shape == (150000, 3)
    elevation = read_map(out / "survey.tif")
    assert (elevation.frame.rows, elevation.frame.cols) == (120, 80)
    assert elevation.valid_share > 0.99


def test_demo_refuses_too_few_points(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "d"), "--points", "10"]) == 2
    assert "--points" in capsys.readouterr().err
