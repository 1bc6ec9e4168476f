"""requirements.lock, which make venv installs as it is (no resolution), against pyproject.toml's pins: a pin changed in
one and not the other would go unnoticed by make venv (`make lock` writes the lock again)."""

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _name(text: str) -> str:
    return re.sub(r"[-_.]+", "-", text).lower()


def _lock() -> dict[str, set[str]]:
    """Package name -> the versions the lock lists for it (one per Python version or platform it distinguishes)."""
    pins: dict[str, set[str]] = {}
    for line in (ROOT / "requirements.lock").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            match = re.fullmatch(r"([A-Za-z0-9][A-Za-z0-9._-]*)==([^ ;]+)\s*(;.*)?", line)
            assert match, f"requirements.lock: not a pinned requirement: {line!r}"
            pins.setdefault(_name(match[1]), set()).add(match[2])
    return pins


def test_the_lock_pins_every_dependency_at_its_pyproject_version():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    requirements = list(project["dependencies"])
    for extra in project["optional-dependencies"].values():
        requirements += [r for r in extra if not r.startswith(f"{project['name']}[")]
    lock = _lock()
    stale = []
    for requirement in requirements:
        name, version = requirement.split("==")
        if lock.get(_name(name)) != {version}:
            stale.append(f"{requirement} (lock: {sorted(lock.get(_name(name), ())) or 'missing'})")
    assert not stale, "requirements.lock is out of date, run `make lock`: " + "; ".join(stale)


def test_the_lock_leaves_out_the_excluded_dependencies():
    excluded = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["uv"]["exclude-dependencies"]
    assert excluded and not {_name(n) for n in excluded} & set(_lock())
