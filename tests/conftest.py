"""Settings shared by the whole suite."""

import os

from hypothesis import settings

# CI replays a fixed set of examples so that a red run is reproducible (and a new bug is found by the
# developers' runs, which explore afresh each time).
settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("dev", print_blob=True)
settings.load_profile("ci" if os.environ.get("CI") else "dev")
