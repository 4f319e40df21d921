"""What a wheel carries: every data file under src/multifinger (configs, templates, the author's
recordings) must match a package-data pattern of pyproject.toml, or a user who installs the
package without a checkout (``pip install multifinger``) would miss it."""

import fnmatch
from pathlib import Path

from multifinger.experiments import tomlio

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "src" / "multifinger"


def test_every_data_file_is_package_data():
    patterns = tomlio.load(ROOT / "pyproject.toml")["tool"]["setuptools"][
        "package-data"]["multifinger"]
    data = [p.relative_to(PKG).as_posix() for p in PKG.rglob("*")
            if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts]
    assert "experiments/recordings/12DOF_exp.mat" in data  # the oracle finds something
    missing = [d for d in data if not any(fnmatch.fnmatch(d, pat) for pat in patterns)]
    assert missing == [], f"not in [tool.setuptools.package-data]: {missing}"


def test_recordings_found_from_the_package_not_the_checkout(tmp_path, monkeypatch):
    from multifinger.experiments.recorded_finger import recording_path
    from multifinger.experiments.recording import RECORDINGS_DIR, find_recording

    monkeypatch.chdir(tmp_path)  # nothing relative to a checkout
    assert find_recording("12DOF_exp.mat").parent == RECORDINGS_DIR
    assert recording_path().parent == RECORDINGS_DIR
    assert RECORDINGS_DIR.is_relative_to(PKG)
