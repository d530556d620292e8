"""Check that ``wrappers`` and ``baselines`` are this distribution's own packages, not unrelated ones shadowing them.

commgrid ships three top-level packages, ``commgrid``, ``wrappers`` and ``baselines``. PyPI has unrelated packages
named ``wrappers`` and ``baselines`` (OpenAI's); when one of them, or a folder of that name, comes earlier on
``sys.path``, Python imports it instead of ours and the failure would read as a missing name deep inside commgrid.
:func:`check_own_packages` runs at ``import commgrid``, before anything is imported from the siblings: it asks where
each would be imported from (``importlib.util.find_spec``, which imports nothing) and whether that folder is the one
beside this ``commgrid`` and holds this distribution's files, and raises an ImportError that says what shadows what and
how to fix it.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

__all__ = ["MARKER_FILES", "check_own_packages"]

# a file of each sibling that the unrelated packages of the same name do not have
MARKER_FILES = {"wrappers": "routing.py", "baselines": "diffcomm.py"}


def _owners(name: str) -> list[str]:
    """The installed distributions that provide the top-level package ``name`` (slow: only on the error path)."""
    try:
        from importlib.metadata import packages_distributions

        return sorted(set(packages_distributions().get(name, [])))
    except Exception:  # metadata of a broken install must not hide the real error
        return []


def _shadow_error(name: str, found: str, expected: Path) -> ImportError:
    others = [owner for owner in _owners(name) if owner != "commgrid"]
    by = f" (installed by the distribution {', '.join(map(repr, others))})" if others else ""
    fix = (f"pip uninstall {' '.join(others)}, or use a separate virtual environment"
           if others else f"rename or move {found}, or take it off sys.path / PYTHONPATH")
    return ImportError(
        f"`import {name}` would load {found}{by}, which is not commgrid's own {name!r} package (expected at "
        f"{expected}). An unrelated package named {name!r} shadows it. Fix: {fix}; then reinstall commgrid "
        "(pip install --force-reinstall --no-deps commgrid, or pip install -e . in a checkout)."
    )


def check_own_packages(names: tuple[str, ...] = ("wrappers", "baselines"), root: Path | None = None) -> None:
    """Raise ImportError if a package of ``names`` would be imported from anywhere but beside this ``commgrid``.

    Args:
        names: the sibling packages to check.
        root: the folder that holds this distribution's packages (default: the parent of this ``commgrid``).

    Raises:
        ImportError: naming the package, where it would be imported from, the distribution that installed it (when
            known) and the fix.

    Example:
        >>> check_own_packages()  # this checkout's wrappers and baselines are its own
    """
    root = Path(__file__).resolve().parent.parent if root is None else root
    for name in names:
        expected = root / name
        spec = importlib.util.find_spec(name)
        if spec is None:
            if expected.is_dir():
                continue  # present but not importable from here (a truncated sys.path): nothing shadows it
            raise ImportError(f"commgrid's {name!r} package is missing (expected at {expected}); reinstall commgrid")
        locations = [Path(location).resolve() for location in (spec.submodule_search_locations or [])]
        found = str(locations[0]) if locations else str(spec.origin)
        if locations != [expected.resolve()] or not (expected / MARKER_FILES[name]).is_file():
            raise _shadow_error(name, found, expected)
