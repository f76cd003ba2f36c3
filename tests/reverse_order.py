"""A pytest plugin that runs the collected tests in reverse order, to find tests that
depend on what an earlier test left behind (a module-scoped page, a server's state).

Load it and ask for it::

    REHAB_TEST_REVERSE=1 python -m pytest -n 0 -p tests.reverse_order -m "slow or not slow" \
        tests/test_dashboard_browser.py

Without ``REHAB_TEST_REVERSE=1`` it changes nothing. Module-scoped fixtures are still
set up once per module: reversing the items keeps each module's tests together.
"""

from __future__ import annotations

import os

import pytest

ENV = "REHAB_TEST_REVERSE"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if os.environ.get(ENV) == "1":
        items.reverse()


def pytest_report_header(config: pytest.Config) -> str | None:
    return "tests in reverse order (REHAB_TEST_REVERSE=1)" if os.environ.get(ENV) == "1" else None
