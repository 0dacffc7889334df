"""environment.yml (conda) and pyproject.toml (pip) must name the same dependencies."""
import re
import sys
import tomllib
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
# conda-forge / pytorch channel names that differ from the PyPI names
CONDA_TO_PYPI = {"pytorch": "torch"}


def _split(req: str):
    m = re.match(r"^\s*([A-Za-z0-9_.\-]+)\s*(.*)$", req)
    assert m, f"cannot parse requirement {req!r}"
    return m.group(1).lower().replace("_", "-"), m.group(2).replace(" ", "")


def _pyproject():
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    project = data["project"]
    reqs = list(project["dependencies"]) + list(project["optional-dependencies"]["dev"])
    return dict(_split(r) for r in reqs)


def _conda():
    env = yaml.safe_load((ROOT / "environment.yml").read_text())
    deps, pip_section = {}, None
    for item in env["dependencies"]:
        if isinstance(item, dict):
            pip_section = item["pip"]
            continue
        name, spec = _split(item)
        if name in ("python", "pip"):
            continue
        deps[CONDA_TO_PYPI.get(name, name)] = spec
    return deps, pip_section


def test_same_dependencies_and_versions():
    pip_deps = _pyproject()
    conda_deps, _ = _conda()
    missing_in_conda = sorted(set(pip_deps) - set(conda_deps))
    missing_in_pip = sorted(set(conda_deps) - set(pip_deps))
    assert not missing_in_conda, f"in pyproject.toml but not environment.yml: {missing_in_conda}"
    assert not missing_in_pip, f"in environment.yml but not pyproject.toml: {missing_in_pip}"
    differ = {k: (pip_deps[k], conda_deps[k]) for k in pip_deps if pip_deps[k] != conda_deps[k]}
    assert not differ, f"version bounds differ (pyproject, conda): {differ}"


def test_conda_installs_local_packages_through_pip():
    _, pip_section = _conda()
    assert pip_section is not None, "environment.yml needs a pip: section"
    assert any(re.fullmatch(r"-e\s+\.(\[dev\])?", p) for p in pip_section), pip_section
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    include = data["tool"]["setuptools"]["packages"]["find"]["include"]
    assert {"coalesce_lite*", "data_gen*"} <= set(include), include


def test_drift_is_detected(tmp_path, monkeypatch):
    """The comparison itself must fail on a drifted file (guards the guard)."""
    env = yaml.safe_load((ROOT / "environment.yml").read_text())
    env["dependencies"] = [d for d in env["dependencies"] if not (isinstance(d, str) and d.startswith("scipy"))]
    (tmp_path / "environment.yml").write_text(yaml.safe_dump(env))
    (tmp_path / "pyproject.toml").write_text((ROOT / "pyproject.toml").read_text())
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    try:
        test_same_dependencies_and_versions()
    except AssertionError as err:
        assert "scipy" in str(err)
    else:
        raise AssertionError("a missing scipy in environment.yml went unnoticed")
