"""The package as a user installs it: a wheel, installed alone into a fresh virtual
environment, runs a built-in scenario away from the repository."""

import json
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_wheel_runs_a_builtin_scenario(tmp_path):
    """Built from the repository, the wheel holds the scenarios, the licence and py.typed;
    installed with no dependencies into a fresh environment (its dependencies reached
    through a .pth file to this environment's site-packages, so nothing is downloaded), it
    imports from there and `itsense-cosim run cylinder_38mm --set duration=1` runs in a
    folder outside the repository."""
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
                    "--no-build-isolation", "-w", str(wheels), str(ROOT)], check=True,
                   capture_output=True, timeout=600)
    wheel = next(wheels.glob("itsense_cosim-0.2.0-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    assert "itsense_cosim/scenarios/builtin/cylinder_38mm.toml" in names
    assert "itsense_cosim/scenarios/builtin/sweeps/envelope.toml" in names
    assert "itsense_cosim/py.typed" in names
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)

    env = tmp_path / "env"
    venv.create(env, with_pip=True)
    python = env / "bin" / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; "
                           "print(sysconfig.get_paths()['purelib'])"], check=True,
                          capture_output=True, text=True).stdout.strip()
    (Path(site) / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([str(python), "-m", "pip", "install", "--quiet", "--no-deps", "--no-index",
                    str(wheel)], check=True, capture_output=True, timeout=600)
    where = subprocess.run([str(python), "-c", "import itsense_cosim; "
                            "print(itsense_cosim.__file__)"], check=True, cwd=tmp_path,
                           capture_output=True, text=True).stdout
    assert where.startswith(site)
    run = subprocess.run([str(env / "bin" / "itsense-cosim"), "run", "cylinder_38mm", "--set",
                          "duration=1", "--no-plots", "--out", "out"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["completed"] and summary["scenario"] == "cylinder_38mm"
