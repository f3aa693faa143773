"""Write the README's generated results tables from their ``docs/results`` JSON files.

Usage: ``python docs/scripts/readme_table.py``. Each table sits between the markers of
``travdocs.README_TABLES``; ``make docs`` fails when one differs from its JSON files.
"""

from __future__ import annotations

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(DOCS / "_ext"))

import travdocs  # noqa: E402  (the docs extension, on the path above)

from trav_env.fileio import atomic_write  # noqa: E402


def main() -> int:
    readme = DOCS.parent / "README.md"
    try:
        new = travdocs.readme_tables(readme.read_text())
    except ValueError as err:
        print(f"readme_table.py: {err}", file=sys.stderr)
        return 2
    atomic_write(readme, lambda handle: handle.write(new.encode()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
