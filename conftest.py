"""Pins the CPU code paths (``.ci/cpu.env``) before numpy or torch load, for the unit tests and
for the notebook kernels that nbval starts (they inherit this process's environment)."""
import os
import sys
from pathlib import Path


def _cpu_env(path=Path(__file__).with_name(".ci") / "cpu.env"):
    pairs = {}
    for line in path.read_text().splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            key, _, value = line.partition("=")
            pairs[key.strip()] = value.strip().strip("\"")
    return pairs


for _key, _value in _cpu_env().items():
    os.environ.setdefault(_key, _value)
_early = sorted({"numpy", "torch"} & set(sys.modules))
if _early:  # too late to pin their kernels in this process (the notebook kernels are still pinned)
    print(f"conftest: {_early} loaded before the CPU paths were pinned", file=sys.stderr)
