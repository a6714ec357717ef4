import importlib.metadata as md
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_find_python_fails_clearly_without_a_312(tmp_path):
    env = {"PATH": str(tmp_path), "HOME": str(tmp_path), "PYENV_ROOT": str(tmp_path / "nopyenv")}
    proc = subprocess.run(
        ["/bin/bash", str(ROOT / "scripts/find_python.sh")], env=env, capture_output=True, text=True
    )
    assert proc.returncode == 1
    assert "Python >= 3.12" in proc.stderr and "PYTHON=" in proc.stderr


def test_find_python_honours_PYTHON_and_finds_a_312():
    env = dict(os.environ, PYTHON=sys.executable)
    out = subprocess.run(
        ["/bin/bash", str(ROOT / "scripts/find_python.sh")],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    version = subprocess.run(
        [out, "-c", "import sys; print(sys.version_info[:2] >= (3, 12))"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert version == "True"


def test_only_headless_opencv_is_installed():
    names = {d.metadata["Name"].lower() for d in md.distributions()}
    assert "opencv-python-headless" in names
    assert "opencv-python" not in names


def test_ci_calls_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci/run").read_text()
    assert "make test" in readme.split("## ", 2)[1]  # in the quick start, before any other section
    assert "make test" in ci
