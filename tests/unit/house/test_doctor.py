"""``embank doctor`` says where each area comes from and warns when two clones mix."""

from __future__ import annotations

from embank.doctor import area_names, report
from tests.support.checkout import ROOT, area_links


def test_doctor_names_the_folder_of_every_area():
    text, code = report(cwd=ROOT)
    assert code == 0
    assert area_names() == sorted(area_links())
    for name in area_links():
        assert f"embank.{name}" in text
        assert str(ROOT / name) in text.splitlines()[area_names().index(name) + 1]
    assert "warning" not in text


def test_doctor_warns_from_inside_another_clone(tmp_path):
    other = tmp_path / "clone"
    (other / "embank").mkdir(parents=True)
    (other / "pyproject.toml").write_text('[project]\nname = "embank"\n')
    text, code = report(cwd=other / "embank")
    assert code == 1
    assert (
        f"warning: you are in the checkout {other.resolve()}, but embank is imported from {ROOT}"
        in text
    )
