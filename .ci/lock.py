#!/usr/bin/env python3
"""Re-solve the dependencies and write the lock: ``python .ci/lock.py``.

What it does, in order:

1. creates a throw-away virtual environment;
2. installs ``torch==2.13.0`` (the CPU build) first, then every dependency that
   ``pyproject.toml`` names, with its ranges (the runtime list and the ``dev``
   extra), exactly as a new user's ``pip`` resolves them today;
3. writes what that environment holds (``pip freeze --all`` but pip itself) to
   ``requirements.lock``, one ``name==version`` line per package, sorted;
4. writes ``environment.yml`` from the same pins, so that conda users get the
   very same versions.

``tests/test_packaging.py`` checks that the three files agree. After a new lock,
``bash .ci/refresh`` re-executes the notebooks and re-runs the evaluation so that
a dependency update is one reviewed change.

Options: ``--from-freeze FILE`` skips steps 1-2 and writes the two files from a
``pip freeze`` listing already made (for a reviewer who wants to see the output
without a new solve).
"""
from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements.lock"
CONDA_ENV = ROOT / "environment.yml"
TORCH = "torch==2.13.0"  # the CPU build that lies on this machine's disk; installed first
PYTHON = "3.11"

_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;#]+)$")


def canonical(name: str) -> str:
    """The normalised project name (PEP 503): lower case, runs of ``-_.`` as one ``-``."""
    return re.sub(r"[-_.]+", "-", name).lower()


def project_requirements() -> list[str]:
    """The runtime and ``dev`` requirements of pyproject.toml, as written there."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return list(project["dependencies"]) + list(project["optional-dependencies"]["dev"])


def parse_freeze(text: str) -> dict[str, str]:
    """``pip freeze`` output -> {canonical name: version}, local labels (``+cpu``) dropped.

    ``torch==2.13.0`` matches the local build ``2.13.0+cpu`` (PEP 440), and the
    lock stays installable where the build is called otherwise.
    """
    pins = {}
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("-e ") or " @ " in line:
            continue  # the project itself or a package from a path: not locked
        m = _PIN.match(line)
        if not m:
            raise ValueError(f"cannot read this line of the freeze: {raw!r}")
        if canonical(m.group(1)) == "pip":
            continue  # the installer is the venv's own; pinning it would downgrade newer ones
        pins[canonical(m.group(1))] = m.group(2).split("+", 1)[0]
    if "torch" not in pins:
        raise ValueError("the freeze holds no torch: the environment was not set up as the README says")
    return dict(sorted(pins.items()))


def solve() -> str:
    """A fresh venv with torch first and the project's ranges; returns its ``pip freeze``."""
    with tempfile.TemporaryDirectory() as tmp:
        venv = Path(tmp) / "venv"
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        pip = [str(venv / "bin" / "python"), "-m", "pip"]
        subprocess.run(pip + ["install", "-q", TORCH], check=True)
        subprocess.run(pip + ["install", "-q", *project_requirements()], check=True)
        # --all: setuptools too (torch requires it at run time); pip itself is left out below
        return subprocess.run(pip + ["freeze", "--all"], check=True, capture_output=True, text=True).stdout


def lock_text(pins: dict[str, str]) -> str:
    head = [
        "# Exact versions of everything the set-up installs (Linux x86_64, Python 3.11).",
        "# Written by `python .ci/lock.py`; do not edit by hand. The stored notebook",
        "# outputs and results/ were produced with these versions.",
    ]
    return "\n".join(head + [f"{name}=={version}" for name, version in pins.items()]) + "\n"


def conda_text(pins: dict[str, str]) -> str:
    lines = [
        "# Conda environment for coalesce_lite, written by `python .ci/lock.py` from",
        "# requirements.lock: the same exact versions, installed by pip from PyPI inside",
        "# a conda Python (tests/test_packaging.py checks that the files agree).",
        "#   conda env create -f environment.yml && conda activate coalesce-lite",
        "# On Linux, PyPI's torch wheel is the CUDA build; for the smaller CPU build,",
        "# install torch==2.13.0 from PyTorch's CPU wheel index first.",
        "name: coalesce-lite",
        "channels:",
        "  - conda-forge",
        "dependencies:",
        f"  - python={PYTHON}",
        "  - pip",
        "  - pip:",
    ]
    lines += [f"      - {name}=={version}" for name, version in pins.items()]
    lines.append("      - -e .[dev]")
    return "\n".join(lines) + "\n"


def write(pins: dict[str, str]) -> None:
    """Write both files atomically (a half-written lock is never left behind)."""
    for path, text in ((LOCK, lock_text(pins)), (CONDA_ENV, conda_text(pins))):
        part = path.with_name(path.name + ".part")
        part.write_text(text)
        part.replace(path)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--from-freeze", type=Path, help="write the lock from this pip freeze listing")
    args = parser.parse_args(argv)
    freeze = args.from_freeze.read_text() if args.from_freeze else solve()
    pins = parse_freeze(freeze)
    write(pins)
    changed = {k: pins[k] for k in ("numpy", "scipy", "torch", "trimesh", "manifold3d") if k in pins}
    print(f"requirements.lock: {len(pins)} packages; {changed}")
    print("environment.yml: the same pins")
    return 0


if __name__ == "__main__":
    sys.exit(main())
