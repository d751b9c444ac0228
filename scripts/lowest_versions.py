"""
The lowest versions pyproject.toml allows, as pip pins: each core dependency at its lower bound,
then those of the extras, or of single packages of an extra, named on the command line
(``.ci/run``'s lowest-versions step installs them, and runs the tests that need nothing more)::

    python scripts/lowest_versions.py extra    # stable-baselines3==2.7.0 sb3-contrib==2.7.0 ... tqdm==... rich==...
"""

import re
import sys
from pathlib import Path

import tomllib

PYPROJECT = Path(__file__).resolve().parent.parent / "pyproject.toml"
LOWER_BOUND = re.compile(r"^([A-Za-z0-9_.\-]+)(\[[^\]]*\])?\s*>=\s*([^,;\s]+)")


def pins(requirements: list[str]) -> list[str]:
    """:return: ``name==lower`` for each requirement with a lower bound
    :raises SystemExit: for a requirement without one (nothing to test it at)"""
    pinned = []
    for requirement in requirements:
        match = LOWER_BOUND.match(requirement)
        if match is None:
            if requirement.startswith(("gymnasium[", "sb3-pg[")):  # gymnasium's own extras, or ours
                continue
            raise SystemExit(f"{requirement!r} has no lower bound")
        name, extras, version = match.groups()
        pinned.append(f"{name}{extras or ''}=={version}")
    return pinned


def main() -> None:
    project = tomllib.loads(PYPROJECT.read_text())["project"]
    requirements = list(project["dependencies"])
    extras = project["optional-dependencies"]
    for name in sys.argv[1:]:
        if name in extras:
            requirements += extras[name]
        else:  # one package of an extra
            requirements += sorted({r for group in extras.values() for r in group if LOWER_BOUND.match(r)
                                    and LOWER_BOUND.match(r).group(1) == name})
    print(" ".join(pins(requirements)))


if __name__ == "__main__":
    main()
