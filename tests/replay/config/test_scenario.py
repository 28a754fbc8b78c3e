from pathlib import Path

import pytest
from pydantic import ValidationError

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
        ('depth = "estimated"', 'depth = "guess"', "is not one of unknown, known, estimated"),
        ("format = 1", "format = 2", "only format 1"),
        ('policy = "self"', 'policy = "fixed:0"', "is not a policy"),
        ("alpha_ef = 233.664147145283", "alpha_ef = 1e9", "alpha_eps"),
        ("steps = 911\n", "", "missing key 'run.steps'"),
        ("\ndt = 0.1", "\ndt = '0.1'", "key 'mpc.dt' must be a number, got str"),
        ("\ndt = 0.1", "\ndt = true", "key 'mpc.dt' must be a number, got bool"),
        ("\ndt = 0.1", "\ndt = nan", "key 'mpc.dt' = nan is out of range (0, 10]"),
        ("max_iter = 50", "max_iter = 50.0", "key 'mpc.max_iter' must be an integer, got float"),
        ("u_bounds = [-319.0, 319.0]", "u_bounds = [-319.0]",
         "key 'mpc.u_bounds' must be a list of 2 numbers"),
        ("u_bounds = [-319.0, 319.0]", "u_bounds = [-319.0, 'x']",
         "key 'mpc.u_bounds[1]' must be a number, got str"),
        ("u_bounds = [-319.0, 319.0]", "u_bounds = [-319.0, 1e5]",
         "key 'mpc.u_bounds[1]' = 100000.0 is out of range [-10000, 10000]"),
        ("u_bounds = [-319.0, 319.0]", "u_bounds = [319.0, -319.0]", "min < max"),
        ("[camera]", "[kamera]", "missing table [camera]"),
        ('name = "paper"', 'name = "paper"\nextra = 1', "unknown key 'extra' (allowed: camera, "),
        ('name = "paper"', "name = 3", "key 'name' must be a string, got int"),
        ('depth = "estimated"', "depth = 1", "key 'mpc.depth' must be a string, got int"),
        ("format = 1\n", "", "missing key 'format' (expected 1)"),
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


#: controller hashes of the committed scenarios (the weight rule's R; paper, border and
#: disturbance with the realisable set through the Jacobian and estimated depth; border's
#: OCP through the arm's actuation map; disturbance's blob tracker with the relative residual
#: limit): logs recorded with them name them. The input set, the actuation map, the approach
#: rule and the blob residual limit enter the hash only when not their defaults, so older
#: logs keep their hashes and reproduce.
PINNED_HASHES = {"border": "c7effd0cb2ba02fa", "disturbance": "797280889cd3ea46",
                 "paper": "38377359fa951935", "rotation": "6f83c3749736a369"}


@pytest.mark.parametrize("name", sorted(PINNED_HASHES))
def test_controller_hash_is_pinned(name: str) -> None:
    sc = load_scenario(PAPER.parent / f"{name}.toml")
    assert sc.controller_hash() == PINNED_HASHES[name]


def test_records_are_frozen_tuples_and_floats() -> None:
    sc = load_scenario(PAPER)
    assert isinstance(sc.target.desired_features, tuple)
    assert isinstance(sc.camera.focal_px, float) and isinstance(sc.camera.width, int)
    assert sc.replace(camera={"focal_px": 600}).camera.focal_px.hex() == (600.0).hex()
    with pytest.raises(ValidationError):
        sc.trigger.xi_bar = 2.0  # type: ignore[misc]
    with pytest.raises(ConfigError, match=r"override: key 'trigger\.sigma' = 2\.0 is out of"):
        sc.replace(trigger={"sigma": 2.0})
    with pytest.raises(ConfigError, match="override: unknown section 'trig'"):
        sc.replace(trig={"sigma": 0.2})


def test_round_trip_and_hash() -> None:
    sc = load_scenario(PAPER)
    from replay.config.validate import dump_toml

    again = scenario_from_text(dump_toml(sc.to_dict()), "again")
    assert again == sc
    assert again.controller_hash() == sc.controller_hash()
    other = sc.replace(trigger={"xi_bar": 2.0})
    assert other.controller_hash() != sc.controller_hash()
    assert sc.replace(run={"steps": 10}).controller_hash() == sc.controller_hash()
