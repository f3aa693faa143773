"""Write the README's headline results table from ``docs/results/travnav_test200.json``.

Usage: ``python docs/scripts/readme_table.py``. The table sits between the markers of
``travdocs.README_TABLE``; ``make docs`` fails when it differs from its JSON file.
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
    text = readme.read_text()
    start, end = travdocs.README_TABLE
    if start not in text or end not in text.split(start, 1)[1]:
        print(f"readme_table.py: README.md has no markers {start} ... {end}", file=sys.stderr)
        return 2
    head, rest = text.split(start, 1)
    tail = rest.split(end, 1)[1]
    new = "\n".join([head + start, *travdocs.readme_table(), end]) + tail
    atomic_write(readme, lambda handle: handle.write(new.encode()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
