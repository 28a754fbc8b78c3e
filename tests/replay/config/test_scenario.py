from pathlib import Path

import pytest

from replay.config.scenario import load_scenario, scenario_from_text
from replay.errors import ConfigError

PAPER = Path(__file__).resolve().parents[3] / "datasets" / "scenarios" / "paper.toml"


def _text() -> str:
    return PAPER.read_text()


def test_paper_loads() -> None:
    sc = load_scenario(PAPER)
    assert sc.mpc.horizon == 6 and sc.mpc.dt == 0.1 and sc.run.steps == 911
    assert sc.camera.centre == (319.5, 239.5)


def test_every_scenario_loads() -> None:
    for p in sorted(PAPER.parent.glob("*.toml")):
        load_scenario(p)


@pytest.mark.parametrize(
    ("old", "new", "needle"),
    [
        ("sigma = 0.5 ", "sigma = 1.5 ", "trigger.sigma' = 1.5 is out of range (0, 1)"),
        ("B = 1.0 ", "B = 0.0 ", "trigger.B' = 0.0 is out of range (0, 1]"),
        ("horizon = 6", "horizon = 'six'", "mpc.horizon' must be an integer"),
        ("horizon = 6", "horizon = 6\nhorizn = 3", "unknown key 'mpc.horizn'"),
        ('depth = "unknown"', 'depth = "guess"', "is not one of unknown, known"),
        ("format = 1", "format = 2", "only format 1"),
        ('policy = "self"', 'policy = "fixed:0"', "is not a policy"),
        ("alpha_ef = 38037.78050873431", "alpha_ef = 1e9", "alpha_eps"),
        ("steps = 911\n", "", "missing key 'run.steps'"),
    ],
)
def test_validation_names_file_key_and_range(old: str, new: str, needle: str) -> None:
    text = _text()
    assert old in text
    with pytest.raises(ConfigError) as err:
        scenario_from_text(text.replace(old, new, 1), "bad.toml")
    msg = str(err.value)
    assert msg.startswith("bad.toml: ") and needle in msg and "\n" not in msg


def test_missing_file_and_bad_toml(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such file"):
        load_scenario(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("format = [")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(bad)


def test_round_trip_and_hash() -> None:
    sc = load_scenario(PAPER)
    from replay.config.scenario import dump_toml

    again = scenario_from_text(dump_toml(sc.to_dict()), "again")
    assert again == sc
    assert again.controller_hash() == sc.controller_hash()
    other = sc.replace(trigger={"xi_bar": 2.0})
    assert other.controller_hash() != sc.controller_hash()
    assert sc.replace(run={"steps": 10}).controller_hash() == sc.controller_hash()
