"""The read-only folder-of-YAML store."""

from __future__ import annotations

from pathlib import Path

import pytest

from edge.errors import (
    ModelNotFoundError,
    StoredModelCorruptError,
    StoreError,
    StoreReadOnlyError,
)
from edge.model import save_model
from edge.store import YamlFolderStore

from .common import make_detection, make_model


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    save_model(make_model("EPAL-1"), tmp_path / "EPAL-1.yaml")
    save_model(make_model("EPAL-2", layers=2), tmp_path / "EPAL-2.json")
    return tmp_path


def test_get_by_file_name(folder: Path) -> None:
    store = YamlFolderStore(folder)
    record = store.get("EPAL-2")
    assert len(record.nominal) == 12 and record.version == 1 and record.current == record.nominal
    with pytest.raises(ModelNotFoundError, match="EPAL-3"):
        store.get("EPAL-3")


@pytest.mark.parametrize("bad_id", ["../EPAL-1", ".hidden", "", "a/b"])
def test_ids_that_cannot_be_file_names(folder: Path, bad_id: str) -> None:
    with pytest.raises(ModelNotFoundError):
        YamlFolderStore(folder).get(bad_id)


def test_corrupt_file_is_corrupt_not_missing(folder: Path) -> None:
    (folder / "EPAL-3.yaml").write_text(
        "pallet_id: EPAL-3\nparcels:\n  - {id: A, size_mm: [1, 2]}\n"
    )
    with pytest.raises(
        StoredModelCorruptError,
        match=r"EPAL-3.yaml: parcel A \(parcels\[0\]\)"
        r"\.center_mm: missing",
    ):
        YamlFolderStore(folder).get("EPAL-3")


def test_file_name_and_pallet_id_must_agree(folder: Path) -> None:
    save_model(make_model("EPAL-1"), folder / "EPAL-9.yaml")
    with pytest.raises(StoredModelCorruptError, match="file name says EPAL-9"):
        YamlFolderStore(folder).get("EPAL-9")


def test_two_files_for_one_pallet_are_refused(folder: Path) -> None:
    save_model(make_model("EPAL-1"), folder / "EPAL-1.json")
    with pytest.raises(StoredModelCorruptError, match="several model files"):
        YamlFolderStore(folder).get("EPAL-1")


def test_entries_list_unreadable_files_too(folder: Path) -> None:
    (folder / "BROKEN.yaml").write_text("pallet_id: [")
    entries = YamlFolderStore(folder).entries()
    assert [(e.pallet_id, e.parcels, bool(e.problem)) for e in entries] == [
        ("BROKEN", 0, True),
        ("EPAL-1", 6, False),
        ("EPAL-2", 12, False),
    ]


def test_writes_are_refused(folder: Path) -> None:
    store = YamlFolderStore(folder)
    model = make_model("EPAL-1")
    for write in (
        lambda: store.import_models([model]),
        lambda: store.mark_picked("EPAL-1", "L1-A1", expected_version=1),
        lambda: store.record_detection("EPAL-1", make_detection(model), expected_version=1),
        lambda: store.delete("EPAL-1"),
    ):
        with pytest.raises(StoreReadOnlyError, match="read-only"):
            write()


def test_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match="does not exist"):
        YamlFolderStore(tmp_path / "nowhere")
