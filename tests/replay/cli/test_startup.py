"""``stibvs-replay --help`` must not pay for the stack: no numpy, OpenCV, CasADi or
pydantic until a command runs (the start-up figure is in ``make bench``)."""

from __future__ import annotations

import subprocess
import sys

HEAVY = ("numpy", "cv2", "casadi", "pydantic", "pandas", "matplotlib", "pybullet")


def test_help_imports_nothing_heavy() -> None:
    code = ("import sys, contextlib, io\n"
            "from replay.cli.main import main\n"
            "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
            "    try:\n"
            "        main(['--help'])\n"
            "    except SystemExit:\n"
            "        pass\n"
            "assert 'periodic' in out.getvalue()\n"
            f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert res.stdout.strip() == ""
