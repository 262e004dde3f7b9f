"""With ``CI=true`` a skipped test fails: everything the suite needs (chromium, the glTF validator,
Blender, ../shared, the word vectors) must be installed there, so CI cannot pass by skipping half
of it. Loaded by tests/conftest.py; outside CI a skip stays a skip (with its reason)."""
from __future__ import annotations

import os

import pytest


def ci_strict() -> bool:
    return os.environ.get("CI", "").strip().lower() == "true"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.skipped and ci_strict() and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        report.outcome = "failed"
        report.longrepr = f"CI=true: a test may not skip; {reason}"
