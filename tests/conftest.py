import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

from hypothesis import HealthCheck, Phase, settings
from hypothesis.database import DirectoryBasedExampleDatabase

# Local runs ("default"): random examples, and the example database in .hypothesis/ (git-ignored)
# replays any failure found until it is fixed.  CI ("ci", selected by .ci/run through
# HYPOTHESIS_PROFILE=ci): the same number of examples, derandomized (the examples are a fixed
# function of each test) and without a database, so a CI run never depends on earlier runs or
# on chance.  Select a profile with HYPOTHESIS_PROFILE=<name> or pytest --hypothesis-profile.
_COMMON = dict(deadline=None, max_examples=40, suppress_health_check=[HealthCheck.too_slow])
# explicit: with CI set in the environment, hypothesis's own defaults derandomize and drop the
# database, and "default" must stay the random local profile whatever the environment
settings.register_profile(
    "default",
    derandomize=False,
    database=DirectoryBasedExampleDatabase(".hypothesis/examples"),
    **_COMMON,
)
settings.register_profile("ci", derandomize=True, database=None, print_blob=True, **_COMMON)
# tools/mutation_check.py: as "ci", without shrinking (only whether a test fails matters there)
settings.register_profile(
    "mutation",
    derandomize=True,
    database=None,
    phases=[Phase.explicit, Phase.reuse, Phase.generate],
    **_COMMON,
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Every ``heavy`` test is also ``slow``: a command-line ``-m "not slow"`` replaces the
    ``-m 'not heavy'`` of the pytest options, and must not then run the heavy suites."""
    for item in items:
        if item.get_closest_marker("heavy") is not None and item.get_closest_marker("slow") is None:
            item.add_marker(pytest.mark.slow)
