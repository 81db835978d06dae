"""The hypothesis profiles of tests/conftest.py: random locally, derandomized in CI."""

from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]


def test_ci_profile_is_derandomized_without_a_database():
    ci = settings.get_profile("ci")
    assert ci.derandomize is True
    assert ci.database is None
    assert ci.deadline is None
    local = settings.get_profile("default")
    assert local.derandomize is False and local.database is not None
    assert ci.max_examples == local.max_examples


def _draws(profile: str) -> list[int]:
    seen: list[int] = []

    @settings(settings.get_profile(profile))
    @given(st.integers(0, 2**62))
    def probe(x):
        seen.append(x)

    probe()
    return seen


def test_ci_profile_draws_the_same_examples_every_run():
    first, second = _draws("ci"), _draws("ci")
    assert len(first) >= 20 and first == second


def test_ci_script_selects_the_ci_profile_before_running_pytest():
    lines = [ln.strip() for ln in (ROOT / ".ci" / "run").read_text().splitlines()]
    select = lines.index("export HYPOTHESIS_PROFILE=ci")
    run = next(i for i, ln in enumerate(lines) if ln.split()[:1] == ["pytest"])
    assert select < run


def test_the_example_database_is_not_committed():
    assert ".hypothesis/" in (ROOT / ".gitignore").read_text().splitlines()
