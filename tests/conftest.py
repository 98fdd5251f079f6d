"""Fixtures shared by several test files: the arms, loaded once per session."""

from __future__ import annotations

import pytest

import robots


@pytest.fixture(scope="session")
def abb() -> robots.Robot:
    return robots.load("abb_irb4600")


@pytest.fixture(scope="session")
def ur10() -> robots.Robot:
    return robots.load("ur10")
