"""Shared fixtures: FMUs built once per test session into a temporary directory."""

from __future__ import annotations

import pytest

from cosim.fmubuild import build_all


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("fmus")
    plant, controller = build_all(out)
    return {"plant": plant, "controller": controller, "dir": out}
