"""Shared test helpers: repository paths and the study data."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware"
DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="session")
def vectors() -> dict:
    return json.loads((ROOT / "docs" / "protocol-v1-vectors.json").read_text())


@pytest.fixture(autouse=True)
def _own_config_dir(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """No test reads or writes the real ~/.config/hatlink (pairings, pins): each test, and
    every process it starts, gets an empty config folder of its own.  A test that sets
    ``HATLINK_CONFIG_DIR`` itself (or removes it, to test the fallbacks) overrides this."""
    monkeypatch.setenv("HATLINK_CONFIG_DIR", str(tmp_path_factory.mktemp("hatlink-config")))
