"""The ``co2ta`` command line: one group, one thin command per job.

Each command translates its options into a call of a service function and prints the answer;
the work itself lives in the modules the commands import (lazily, so that ``co2ta --help`` is fast).
"""

from __future__ import annotations

import click


@click.group()
@click.version_option(package_name="co2ta")
def main() -> None:
    """co2ta: WLTP to NEDC CO2 correlation for type approval."""


if __name__ == "__main__":
    main()
