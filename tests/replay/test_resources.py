"""Built-in files by name (:mod:`replay.resources`) and the command-line flags that take
them."""

from __future__ import annotations

from pathlib import Path

import pytest

from replay.cli.main import main as replay_main
from replay.config.scenario import load_scenario, with_xi_model
from replay.errors import ConfigError
from replay.log.provenance import git_revision
from replay.resources import KINDS, builtin, default_platform, names, resolve

ROOT = Path(__file__).resolve().parents[2]
LOG = ROOT / "datasets" / "logs" / "paper-self-352.mcap"


def test_every_dataset_file_is_a_builtin() -> None:
    for kind in KINDS:
        files = sorted(p.stem for p in (ROOT / "datasets" / kind).glob("*.toml"))
        assert files and names(kind) == files
        assert builtin(kind, files[0]).read_bytes() == \
            (ROOT / "datasets" / kind / f"{files[0]}.toml").read_bytes()
    assert default_platform().name == "laptop.toml"


def test_resolve_takes_a_name_or_a_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                        ) -> None:
    monkeypatch.chdir(tmp_path)
    assert resolve("scenarios", "paper") == builtin("scenarios", "paper.toml")
    own = tmp_path / "paper"  # a file of that name in the working folder wins
    own.write_text("")
    assert resolve("scenarios", "paper") == Path("paper")
    assert resolve("budgets", "sub/ci") == Path("sub/ci")  # a path: its reader says why
    with pytest.raises(ConfigError, match=r"nosuch: no such file, and no built-in budget of "
                       r"that name \(built-in: ci, paper\)"):
        resolve("budgets", "nosuch")


def test_a_scenario_by_name_reads_its_xi_model() -> None:
    sc = load_scenario(resolve("scenarios", "push"))
    assert sc.xi_model is not None
    paper = with_xi_model(sc, "paper")
    assert paper.trigger.xi_model == "paper"
    assert paper.xi_model == load_scenario(resolve("scenarios", "paper")).xi_model


def test_replay_flags_take_names(capsys: pytest.CaptureFixture[str]) -> None:
    assert replay_main([str(LOG), "--steps", "3", "--policy", "certified", "--plant", "log",
                        "--xi-model", "paper-noisy", "--json"]) == 0
    assert '"policy": "certified"' in capsys.readouterr().out
    assert replay_main([str(LOG), "--scenario", "nosuch"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("stibvs-replay: error: nosuch: no such file, and no built-in "
                          "scenario of that name (built-in: border, ")
    assert len(err.splitlines()) == 1


def test_git_revision_of_the_checkout() -> None:
    rev = git_revision()
    assert rev != "unknown" and len(rev.removesuffix("+dirty")) == 40
