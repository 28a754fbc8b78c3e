"""The wheel works outside the checkout: built from a copy of the sources (``pip wheel
--no-deps``), installed into a new virtual environment, and every command run from an empty
folder on the shipped reference log.

The new environment takes the dependencies from the running interpreter's site-packages
through a ``.pth`` line: a folder named there is put on ``sys.path`` but, not being a site
folder, its own ``.pth`` files are not run, so the editable install's finder of the
development environment (``__editable__...pth``) never maps ``replay`` back to the
checkout. The commands write their byte code under one folder (``PYTHONPYCACHEPREFIX``),
where it mirrors the path of every source file they imported: the installed packages' files
must be there, the checkout's never.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "datasets" / "logs" / "paper-self-352.mcap"
PACKAGES = ("replay", "verify", "sim_recorder")


class Installed:
    """The new environment: its interpreter, its site-packages, an empty folder to run in
    and the folder of the byte code of what ran."""

    def __init__(self, venv: Path, site: Path, cwd: Path, pycache: Path) -> None:
        self.venv, self.site, self.cwd, self.pycache = venv, site, cwd, pycache

    def run(self, *argv: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
        """``argv[0]`` from the environment's ``bin`` (a command or ``python``), run in the
        empty folder with no ``PYTHONPATH``, its byte code written under :attr:`pycache`."""
        env = {k: v for k, v in os.environ.items()
               if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONDONTWRITEBYTECODE")}
        env["PYTHONPYCACHEPREFIX"] = str(self.pycache)
        return subprocess.run([str(self.venv / "bin" / argv[0]), *argv[1:]], cwd=self.cwd,
                              env=env, capture_output=True, text=True, timeout=timeout)

    def imported(self, where: Path) -> set[str]:
        """The modules below the folder ``where`` that the commands so far imported, as
        paths relative to it without the suffix (``replay/runs/log``)."""
        mirror = self.pycache / where.relative_to(where.anchor)
        return {str(p.relative_to(mirror).with_suffix("").with_suffix(""))
                for p in mirror.rglob("*.pyc")}

    def ran_installed(self, *modules: str) -> None:
        """``modules`` were imported from the environment, nothing from the checkout."""
        assert set(modules) <= self.imported(self.site)
        assert not any(m.startswith(PACKAGES) for m in self.imported(ROOT))


def copy_sources(dst: Path) -> None:
    """What the wheel is made of, copied (a build in the checkout would leave ``build/``
    there, and a stale ``build/lib`` goes into the next wheel)."""
    skip = shutil.ignore_patterns("__pycache__", "*.so", "*.partial", "logs")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, dst / name)
    for name in (*PACKAGES, "datasets"):
        shutil.copytree(ROOT / name, dst / name, symlinks=True, ignore=skip)


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Installed:
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"
    src.mkdir()
    copy_sources(src)
    dist = base / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist),
                    str(src)], check=True, timeout=600)
    (wheel,) = dist.glob("stibvs-*.whl")
    venv = base / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = str(venv / "bin" / "python")
    site = Path(subprocess.run([py, "-c", "import sysconfig; print(sysconfig.get_path("
                                "'purelib'))"], capture_output=True, text=True,
                               check=True).stdout.strip())
    deps = dict.fromkeys(sysconfig.get_path(k) for k in ("purelib", "platlib"))
    (site / "dependencies.pth").write_text("".join(f"{d}\n" for d in deps))
    subprocess.run([sys.executable, "-m", "pip", "--python", py, "install", "-q", "--no-deps",
                    "--no-index", "--no-compile", str(wheel)], check=True, timeout=300)
    cwd = base / "empty"
    cwd.mkdir()
    return Installed(venv, site, cwd, base / "pycache")


def test_the_installed_packages_are_imported(installed: Installed) -> None:
    code = ("import json, sys, replay, verify, sim_recorder\n"
            "print(json.dumps({'files': [m.__file__ for m in (replay, verify, sim_recorder)],"
            " 'path': sys.path}))")
    res = installed.run("python", "-c", code)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    for name, file in zip(PACKAGES, out["files"], strict=True):
        assert Path(file) == installed.site / name / "__init__.py"
    assert not any((installed.cwd / p).resolve() == ROOT for p in out["path"])
    installed.ran_installed("replay/__init__", "verify/__init__", "sim_recorder/__init__")


def test_replay_reproduces_the_reference_log(installed: Installed) -> None:
    res = installed.run("stibvs-replay", str(LOG), "--expect-reproduce", "--json")
    assert res.returncode == 0, res.stderr[-2000:]
    assert json.loads(res.stdout)["reproduced"] is True
    installed.ran_installed("replay/cli/main", "replay/runs/log", "replay/resources",
                            "replay/stack/mpc/kernel", "replay/stack/tracking/native")


def test_audit(installed: Installed) -> None:
    res = installed.run("stibvs-verify", "audit", str(LOG), "--json")
    assert res.returncode == 1, res.stderr[-2000:]  # the paper's audits fail for `self`
    audits = json.loads(res.stdout)[str(LOG)]
    assert audits["constraints"]["verdict"] == "pass"
    assert audits["lemma2"]["verdict"] == "fail"
    installed.ran_installed("verify/cli", "verify/audits/paper")


def test_report(installed: Installed) -> None:
    res = installed.run("stibvs-verify", "report", str(LOG), "-o", "rep")
    assert res.returncode == 0, res.stderr[-2000:]
    assert (installed.cwd / "rep" / "index.html").is_file()
    installed.ran_installed("verify/report/build")


def test_record_a_builtin_scenario(installed: Installed) -> None:
    res = installed.run("stibvs-record", "--scenario", "paper", "--steps", "4", "--width",
                        "160", "-o", "rec.mcap", "--json")
    assert res.returncode == 0, res.stderr[-2000:]
    assert json.loads(res.stdout)["steps"] == 4
    assert (installed.cwd / "rec.mcap").stat().st_size > 0
    installed.ran_installed("sim_recorder/cli", "sim_recorder/record")
