"""Shared fixtures: the FMUs are built once per test session into a temporary folder."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory):
    from orchestration.fmu_build import build_fmus

    return build_fmus(tmp_path_factory.mktemp("fmus"))
