"""The end-of-run report beside safety-filter fallbacks (harness.checks.ErrorChecker.report)."""

import contextlib
import io

import numpy as np

from harness.checks import ErrorChecker
from harness.robotarium import Robotarium

STILL = np.zeros((2, 2))


def test_no_errors_text_only_without_fallbacks():
    c = ErrorChecker(2)
    c.check(np.array([[0.0, 0.5], [0.0, 0.0], [0.0, 0.0]]), STILL)
    plain = c.report()
    assert plain.endswith("No errors in your simulation! Acceptance of your experiment is likely!")
    assert c.report(fallbacks=0) == plain
    text = c.report(fallbacks=2)
    assert "No errors in your simulation!" not in text
    assert text.endswith("No Robotarium errors; 2 safety-filter fallbacks")
    assert c.report(fallbacks=1).endswith("No Robotarium errors; 1 safety-filter fallback")
    assert text.splitlines()[:2] == plain.splitlines()[:2]  # same header and duration


def test_fallbacks_listed_after_errors():
    c = ErrorChecker(2)
    c.check(np.array([[0.0, 0.05], [0.0, 0.0], [0.0, np.pi]]), STILL)  # collided
    text = c.report(fallbacks=3)
    assert "iteration(s) where robots collided." in text
    assert text.rstrip().endswith("3 safety-filter fallbacks (harness check)")
    assert "No Robotarium errors" not in text and "No errors" not in text


def test_robotarium_reports_its_safety_fallbacks():
    r = Robotarium(2, False, False, np.array([[0.0, 0.5], [0.0, 0.0], [0.0, 0.0]]))
    r.get_poses()
    r.step()
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        r.call_at_scripts_end()
    assert "No errors in your simulation!" in out.getvalue()
    r.safety_fallbacks = 4
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        r.call_at_scripts_end()
    assert "No Robotarium errors; 4 safety-filter fallbacks" in out.getvalue()
    assert "No errors in your simulation!" not in out.getvalue()
