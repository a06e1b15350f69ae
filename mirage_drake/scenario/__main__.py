"""``python -m mirage_drake.scenario OLD.yaml > NEW.yaml``: an older scenario file rewritten to
today's fields (``changes.py``)."""

import argparse
import sys
from pathlib import Path

from mirage_drake.scenario.changes import MigrateScenarioText


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m mirage_drake.scenario",
        description="Print an old scenario file rewritten to today's fields (comments are not "
        "kept; the values are).")
    parser.add_argument("file", type=Path, help="the old scenario YAML file")
    args = parser.parse_args(argv)
    sys.stdout.write(MigrateScenarioText(args.file.read_text()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
