"""The built wheel (not the editable checkout) works from a folder outside the checkout: bundled configs as
package data, ``python -m fgcal``, the demo's recipe, a short real job (issue 20 item 4; docs/install.md)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _run(cmd: list[str], cwd: Path, env: dict, timeout: float = 120) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{cmd}: {proc.stdout}\n{proc.stderr}"
    return proc


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, Path, dict]:
    """(site folder, a working folder outside the checkout, env) with the wheel installed by pip --target."""
    pytest.importorskip("setuptools", minversion="77")
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"                    # a copy: building writes build/ and *.egg-info next to pyproject.toml
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(REPO / name, src / name)
    shutil.copytree(REPO / "configs", src / "configs")
    shutil.copytree(REPO / "fgcal", src / "fgcal", symlinks=True, ignore=shutil.ignore_patterns("__pycache__"))
    env = {**os.environ, "PIP_DISABLE_PIP_VERSION_CHECK": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    env.pop("PYTHONPATH", None)
    pip = [sys.executable, "-m", "pip", "--quiet"]
    _run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(base / "dist"), str(src)], base, env, 300)
    wheel = next((base / "dist").glob("fgcal-*.whl"))
    site = base / "site"
    _run([*pip, "install", "--no-deps", "--target", str(site), str(wheel)], base, env, 300)
    work = base / "work"
    work.mkdir()
    return site, work, {**env, "PYTHONPATH": str(site)}


def test_wheel_holds_the_package_data(installed):
    site, _, _ = installed
    wheel = next((site.parent / "dist").glob("fgcal-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {f"fgcal/configs/{p.parent.name}/{p.name}" for p in REPO.glob("configs/*/*.yaml")}
    assert expected and expected <= names
    assert {"fgcal/py.typed", "fgcal/__main__.py"} <= names
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    meta = next(zipfile.ZipFile(wheel).read(n).decode() for n in names if n.endswith(".dist-info/METADATA"))
    assert "License-Expression: MIT" in meta


def test_installed_package_runs_outside_the_checkout(installed):
    site, work, env = installed
    py = [sys.executable]
    found = _run([*py, "-c", "import fgcal; from fgcal.cli.cmd_demo import DEMO_CONFIG; from fgcal.io.bundled import "
                             "bundled_config; from fgcal.sim.simulate import load_sim_config; "
                             "c = load_sim_config(bundled_config(*DEMO_CONFIG)); "
                             "print(fgcal.__file__, c.path, c.scene.robot_nominal.n_joints)"], work, env).stdout.split()
    assert Path(found[0]).is_relative_to(site), found                    # the wheel's fgcal, not the checkout
    assert Path(found[1]).is_relative_to(site) and found[2] == "6"       # the demo's recipe and its robot resolve
    assert "Exit codes" in _run([*py, "-m", "fgcal", "--help"], work, env).stdout
    job = _run([*py, "-m", "fgcal", "paper-sim", "-q"], work, env).stdout   # a real job on the bundled ur5.yaml
    assert "nominal" in job and "rank 42/42" in job
    demo_help = _run([*py, "-m", "fgcal", "demo", "--help"], work, env).stdout
    assert str(site) not in demo_help and "site-packages" not in demo_help
    assert "datasets/ur5-ram-sim" in demo_help and "out/demo-report" in demo_help
    assert not any(work.iterdir())                                        # --help wrote nothing
