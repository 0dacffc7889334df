"""The three dependency files agree: pyproject.toml (ranges), requirements.lock (exact
versions, written by .ci/lock.py) and environment.yml (conda, the same pins)."""
import importlib.util
import re
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
import yaml
from packaging.markers import default_environment
from packaging.requirements import Requirement

from coalesce_lite.versions import check_versions, read_lock, version_report

ROOT = Path(__file__).resolve().parents[1]


def _lock_module():
    spec = importlib.util.spec_from_file_location("ci_lock", ROOT / ".ci" / "lock.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


lock_tool = _lock_module()


def _readme_command(tag):
    lines = (ROOT / "README.md").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if f"<!-- ci:{tag} -->" in line)
    fence = next(i for i in range(start, len(lines)) if lines[i].startswith("```"))
    return lines[fence + 1]


def _conda_pins(env_text):
    env = yaml.safe_load(env_text)
    pip_section = next(item["pip"] for item in env["dependencies"] if isinstance(item, dict))
    pins = {}
    for line in pip_section:
        if "==" in line:
            name, version = line.split("==")
            pins[lock_tool.canonical(name)] = version
    return env, pip_section, pins


def pyproject_problems(pyproject_text, pins):
    """Requirements of pyproject.toml that the lock leaves out or pins outside their range."""
    project = tomllib.loads(pyproject_text)["project"]
    problems = []
    for line in list(project["dependencies"]) + list(project["optional-dependencies"]["dev"]):
        req = Requirement(line)
        name = lock_tool.canonical(req.name)
        if name not in pins:
            problems.append(f"{req.name} is not in the lock")
        elif not req.specifier.contains(pins[name], prereleases=True):
            problems.append(f"{req.name}=={pins[name]} is outside pyproject's {req.specifier}")
    return problems


def test_lock_covers_pyproject_within_its_ranges():
    assert pyproject_problems((ROOT / "pyproject.toml").read_text(), read_lock(ROOT / "requirements.lock")) == []


def test_drift_is_detected():
    """The comparison fails on a lock that drops a package or pins outside a range (guards the guard)."""
    pins = read_lock(ROOT / "requirements.lock")
    text = (ROOT / "pyproject.toml").read_text()
    without_scipy = {k: v for k, v in pins.items() if k != "scipy"}
    assert pyproject_problems(text, without_scipy) == ["scipy is not in the lock"]
    assert pyproject_problems(text, {**pins, "manifold3d": "4.0.0"}) == [
        "manifold3d==4.0.0 is outside pyproject's <4,>=3.0"]


def test_pyproject_bounds_manifold3d_below_4():
    """manifold3d 4 triangulates booleans differently: every stored notebook number moved."""
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    spec = next(Requirement(d).specifier for d in deps if Requirement(d).name == "manifold3d")
    assert not spec.contains("4.0.0") and spec.contains("3.5.5")


def test_lock_and_conda_env_are_what_the_lock_script_writes():
    """Both files come from .ci/lock.py and the same pins: hand edits or a stale one fail here."""
    pins = read_lock(ROOT / "requirements.lock")
    assert (ROOT / "requirements.lock").read_text() == lock_tool.lock_text(pins)
    assert (ROOT / "environment.yml").read_text() == lock_tool.conda_text(pins)
    env, pip_section, conda_pins = _conda_pins((ROOT / "environment.yml").read_text())
    assert conda_pins == pins
    assert "-e .[dev]" in pip_section and "python=3.11" in env["dependencies"]


def test_lock_is_closed_under_the_installed_requirements():
    """Every package a locked package requires (on this platform) is locked too."""
    pins = read_lock(ROOT / "requirements.lock")
    env = default_environment()
    missing = set()
    for name in pins:
        try:
            requires = metadata.requires(name) or []
        except metadata.PackageNotFoundError:
            missing.add(f"{name} (locked but not installed: set up with the README's command)")
            continue
        for line in requires:
            req = Requirement(line)
            if req.marker is not None and not req.marker.evaluate({**env, "extra": ""}):
                continue
            if lock_tool.canonical(req.name) not in pins:
                missing.add(f"{req.name} (required by {name})")
    assert not missing, sorted(missing)


def test_readme_and_ci_install_through_the_lock():
    setup = _readme_command("setup")
    assert "-r requirements.lock" in setup and '-e ".[dev]"' in setup, setup
    ci = (ROOT / ".ci" / "run").read_text()
    torch_first = re.search(r"pip install (torch==[0-9.]+)", ci)
    assert torch_first and torch_first.group(1) == f"torch=={read_lock(ROOT / 'requirements.lock')['torch']}"
    assert lock_tool.TORCH == torch_first.group(1)


def test_conda_env_installs_local_packages():
    include = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]["include"]
    assert {"coalesce_lite*", "data_gen*"} <= set(include), include


def test_parse_freeze_drops_local_labels_and_pip_and_refuses_garbage():
    pins = lock_tool.parse_freeze("Torch==2.13.0+cpu\nscikit_image==0.26.0\npip==23.2.1\n-e git+x#egg=coalesce_lite\n")
    assert pins == {"scikit-image": "0.26.0", "torch": "2.13.0"}
    with pytest.raises(ValueError, match="cannot read"):
        lock_tool.parse_freeze("torch==2.13.0\nnumpy>=1\n")
    with pytest.raises(ValueError, match="no torch"):
        lock_tool.parse_freeze("numpy==2.0\n")


def test_read_lock_errors(tmp_path):
    with pytest.raises(ValueError, match="no lock file"):
        read_lock(tmp_path / "missing.lock")
    bad = tmp_path / "bad.lock"
    bad.write_text("# header\nnumpy==2.4.6\nscipy>=1.11\n")
    with pytest.raises(ValueError, match="line 3 is not an exact"):
        read_lock(bad)
    empty = tmp_path / "empty.lock"
    empty.write_text("# nothing\n")
    with pytest.raises(ValueError, match="pins no package"):
        read_lock(empty)


def test_check_versions_flags_what_differs(tmp_path):
    numpy_version = metadata.version("numpy")
    lock = tmp_path / "requirements.lock"
    lock.write_text(f"numpy=={numpy_version}\nscipy==0.0.1\n")
    rows = check_versions(["numpy", "scipy", "no-such-package-here"], lock=lock)
    assert [r.ok for r in rows] == [True, False, False]
    assert rows[2].installed is None and rows[2].locked is None
    report = version_report(rows)
    assert "WARNING: scipy" in report and "WARNING: numpy" not in report
    assert "WARNING: no-such-package-here is missing" in report
    with pytest.raises(ValueError, match="sequence of names"):
        check_versions("numpy", lock=lock)


def test_cpu_code_paths_are_pinned_for_every_test_and_notebook():
    """conftest.py applies .ci/cpu.env before numpy and torch load (nbval's kernels inherit it)."""
    import os
    import subprocess

    pinned = {}
    for line in (ROOT / ".ci" / "cpu.env").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            key, _, value = line.partition("=")
            pinned[key] = value.strip('"')
    assert {"NPY_DISABLE_CPU_FEATURES", "ATEN_CPU_CAPABILITY", "MKL_CBWR"} <= set(pinned)
    assert {k: os.environ.get(k) for k in pinned} == pinned
    # the shell scripts read the same file: a sourced copy gives the same values
    shell = subprocess.run(["bash", "-c", "set -a; . .ci/cpu.env; set +a; env"], cwd=ROOT, check=True,
                           capture_output=True, text=True, env={"PATH": os.environ["PATH"]}).stdout
    assert {k: v for k, v in (l.split("=", 1) for l in shell.splitlines() if "=" in l) if k in pinned} == pinned
    assert "execute-notebooks" in (ROOT / ".ci" / "refresh").read_text()


def test_library_version_is_pyprojects():
    import re

    from coalesce_lite import __version__
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert re.search(r'^version = "([^"]+)"', pyproject, re.M).group(1) == __version__
