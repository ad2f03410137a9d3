"""Render the README's benchmark tables from ``benchmarks/results/*.json``.

Every benchmark writes its results with ``_common.write_results(name, rows, markdown=...)``.
The README marks where each table goes::

    <!-- bench:NAME -->
    ...replaced...
    <!-- /bench:NAME -->

Usage::

    python benchmarks/render_readme.py          # rewrite README.md in place
    python benchmarks/render_readme.py --check  # exit 1 if README.md is out of date
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
BLOCK = re.compile(
    r"(<!-- bench:(?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /bench:(?P=name) -->)", re.S
)


def render_block(name: str) -> str:
    """Markdown for one results file: the table, then the machine and the command."""
    path = RESULTS / f"{name}.json"
    if not path.exists():
        raise SystemExit(f"render_readme: no results for bench:{name} ({path} missing)")
    data = json.loads(path.read_text())
    lines = [data["markdown"].rstrip(), ""]
    if data.get("command"):
        lines.append(f"`{data['command']}` on {data['machine']}")
    else:
        lines.append(f"Machine: {data['machine']}")
    return "\n".join(lines) + "\n"


def render(text: str) -> str:
    """README text with every bench block replaced."""
    return BLOCK.sub(lambda m: m.group(1) + render_block(m.group("name")) + m.group(4), text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="fail if README.md is out of date")
    ap.add_argument("--readme", type=Path, default=ROOT / "README.md")
    args = ap.parse_args(argv)
    text = args.readme.read_text()
    new = render(text)
    if args.check:
        if new != text:
            print("README.md benchmark tables are out of date: run benchmarks/render_readme.py")
            return 1
        return 0
    args.readme.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
