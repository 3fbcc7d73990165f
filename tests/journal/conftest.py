"""A state directory per test, and a journal in it closed afterwards."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from edge.journal import Journal, JournalConfig


@pytest.fixture
def state(tmp_path: Path) -> Path:
    folder = tmp_path / "state"
    folder.mkdir()
    return folder


@pytest.fixture
def journal(state: Path) -> Iterator[Journal]:
    with Journal(JournalConfig(keep_ok_frames_every=1), state) as j:
        yield j
