"""The workbooks shipped with co2ta: the official CO2MPAS demo input, as given and with a family id.

Its own package, importing nothing else of co2ta, so that a process that only needs a workbook's path (the
side-by-side benchmark, before it starts the processes it measures) stays small.
"""

from importlib import resources
from pathlib import Path


def demo_path(ta: bool = False) -> Path:
    """The shipped official demo input; ``ta=True`` for its copy with a family id."""
    name = "co2mpas_conventional_ta.xlsx" if ta else "co2mpas_conventional.xlsx"
    return Path(str(resources.files("app.data") / name))
