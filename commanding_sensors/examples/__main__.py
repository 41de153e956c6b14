"""``python -m examples``: list the runnable examples, one line each."""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path

HERE = Path(__file__).parent


def main() -> None:
    print(
        "Runnable examples (python -m commanding_sensors.examples.NAME from anywhere, "
        "python -m examples.NAME from the repository's root; --help for options):"
    )
    for module in sorted(pkgutil.iter_modules([str(HERE)]), key=lambda m: m.name):
        if module.name.startswith("_"):
            continue
        doc = importlib.import_module(f"{__package__}.{module.name}").__doc__ or ""
        first = doc.strip().splitlines()[0] if doc.strip() else ""
        print(f"  {module.name:<14} {first}")


if __name__ == "__main__":
    main()
