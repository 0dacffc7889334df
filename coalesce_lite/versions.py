"""Installed package versions against the lock the course outputs were made with.

The stored notebook outputs and ``results/`` come from the exact versions in
the repository's ``requirements.lock``. A different release of a geometry or
numerics package (manifold3d, trimesh, numpy, scipy, torch, ...) can move
every printed number a little, so the course's first notebook compares what is
installed with the lock and says which packages differ.

Example
-------
>>> from coalesce_lite.versions import check_versions, version_report
>>> rows = check_versions()            # doctest: +SKIP
>>> print(version_report(rows))        # doctest: +SKIP
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

__all__ = ["__version__", "KEY_PACKAGES", "VersionCheck", "find_lock", "read_lock", "check_versions", "version_report"]

#: This library's version (``coalesce_lite.__version__``; the same as ``pyproject.toml``'s), stored
#: in checkpoints and datasets. Defined here, low in the package, so that modules can read it
#: without importing the package itself.
__version__ = "0.1.0"

#: The packages whose versions decide the course's numbers and pictures, plus the notebook checker.
KEY_PACKAGES = ("numpy", "scipy", "torch", "trimesh", "manifold3d", "scikit-image", "networkx",
                "matplotlib", "pillow", "vtk", "pyvista", "nbval")

_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;#]+)$")


def _canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _public(version: str) -> str:
    """``2.13.0+cpu`` -> ``2.13.0``: the lock pins public versions, builds may add a local label."""
    return version.split("+", 1)[0]


@dataclass(frozen=True)
class VersionCheck:
    """One package: its installed version (``None`` when missing) and its locked one (``None`` when unlocked)."""

    name: str
    installed: str | None
    locked: str | None

    @property
    def ok(self) -> bool:
        """True when the package is installed at exactly the locked version."""
        return (self.installed is not None and self.locked is not None
                and _public(self.installed) == self.locked)


def find_lock() -> Path | None:
    """The ``requirements.lock`` beside the package (a source checkout), or ``None`` (an installed wheel)."""
    path = Path(__file__).resolve().parents[1] / "requirements.lock"
    return path if path.is_file() else None


def read_lock(path: str | Path) -> dict[str, str]:
    """Read a lock file: ``{canonical name: version}``.

    Parameters
    ----------
    path : str or Path
        A file of ``name==version`` lines; blank lines and ``#`` comments are skipped.

    Raises
    ------
    ValueError
        If the file is missing or a line is not an exact ``name==version`` pin.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no lock file at {path}")
    pins = {}
    for number, raw in enumerate(path.read_text().splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        m = _PIN.match(line)
        if not m:
            raise ValueError(f"{path.name} line {number} is not an exact name==version pin: {raw!r}")
        pins[_canonical(m.group(1))] = m.group(2)
    if not pins:
        raise ValueError(f"{path.name} pins no package")
    return pins


def check_versions(packages=KEY_PACKAGES, lock: str | Path | None = None) -> list[VersionCheck]:
    """Compare installed versions with the lock.

    Parameters
    ----------
    packages : sequence of str
        Distribution names to check (default: :data:`KEY_PACKAGES`).
    lock : str or Path, optional
        The lock file; default :func:`find_lock`. Without one every ``locked`` is ``None``.

    Returns
    -------
    list of VersionCheck
        One row per package, in the order given.
    """
    if isinstance(packages, str):
        raise ValueError("packages should be a sequence of names, not one string")
    lock = find_lock() if lock is None else lock
    pins = read_lock(lock) if lock is not None else {}
    rows = []
    for name in packages:
        try:
            installed = metadata.version(name)
        except metadata.PackageNotFoundError:
            installed = None
        rows.append(VersionCheck(name, installed, pins.get(_canonical(name))))
    return rows


def version_report(rows: list[VersionCheck]) -> str:
    """A table of the rows and one warning line per package that differs from the lock."""
    width = max(len(r.name) for r in rows)
    lines = [f"{'package':<{width}}  {'installed':<12}  locked"]
    for r in rows:
        lines.append(f"{r.name:<{width}}  {r.installed or 'missing':<12}  {r.locked or '-'}")
    if all(r.locked is None for r in rows):
        lines.append("WARNING: no requirements.lock found: the versions that made the stored outputs are unknown here.")
        return "\n".join(lines)
    differ = [r for r in rows if not r.ok]
    for r in differ:
        lines.append(f"WARNING: {r.name} {r.installed or 'is missing'} differs from the lock "
                     f"({r.locked or 'not locked'}): stored numbers may not match.")
    if not differ:
        lines.append("all match the lock: the stored outputs should reproduce exactly")
    return "\n".join(lines)
