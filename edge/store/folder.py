"""A read-only store for small sites: a folder of model files, one per pallet.

The file for pallet ``EPAL-000123`` is ``EPAL-000123.yaml`` (or ``.yml``,
``.json``) and must carry that ``pallet_id``. Nothing is written: picks and
detections cannot be recorded (:class:`~edge.errors.StoreReadOnlyError`);
sites that de-palletize over several cycles use the SQLite store.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import NoReturn

from edge.errors import (
    ModelError,
    ModelNotFoundError,
    StoredModelCorruptError,
    StoreError,
    StoreReadOnlyError,
)
from edge.model import PalletModel, load_model
from edge.result import Detection
from edge.store.base import (
    MODEL_SUFFIXES,
    ImportResult,
    PalletRecord,
    StoreEntry,
    from_timestamp,
)

# The one version a folder model has: files are replaced, not written through the store.
FOLDER_VERSION = 1


class YamlFolderStore:
    """A :class:`~edge.store.base.ModelStore` over a folder of model files, read-only."""

    writable = False

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.location = str(self.folder)
        if not self.folder.is_dir():
            raise StoreError(f"{self.folder}: the model folder does not exist")

    def _files(self, pallet_id: str) -> list[Path]:
        if (
            not pallet_id
            or pallet_id.startswith(".")
            or "/" in pallet_id
            or "\\" in pallet_id
            or "\x00" in pallet_id
        ):
            raise ModelNotFoundError(f"{self.folder}: {pallet_id!r} cannot name a model file")
        return [
            p for suffix in MODEL_SUFFIXES if (p := self.folder / f"{pallet_id}{suffix}").is_file()
        ]

    def _load(self, path: Path, pallet_id: str) -> PalletRecord:
        try:
            model = load_model(path)
            mtime = path.stat().st_mtime
        except ModelError as err:
            raise StoredModelCorruptError(str(err)) from err
        except OSError as err:
            raise StoreError(f"{path}: cannot read: {err.strerror or err}") from err
        if model.pallet_id != pallet_id:
            raise StoredModelCorruptError(
                f"{path}: pallet_id: {model.pallet_id}, but the file name says {pallet_id}"
            )
        moment = from_timestamp(mtime)
        return PalletRecord(model, FOLDER_VERSION, moment, moment)

    def get(self, pallet_id: str) -> PalletRecord:
        try:
            files = self._files(pallet_id)
        except OSError as err:
            raise StoreError(f"{self.folder}: cannot read: {err.strerror or err}") from err
        if not files:
            raise ModelNotFoundError(f"{self.folder}: no model file for pallet {pallet_id}")
        if len(files) > 1:
            raise StoredModelCorruptError(
                f"{self.folder}: pallet {pallet_id} has several model files: "
                f"{', '.join(p.name for p in files)}"
            )
        return self._load(files[0], pallet_id)

    def entries(self) -> list[StoreEntry]:
        try:
            files = sorted(
                p
                for p in self.folder.iterdir()
                if p.is_file() and p.suffix.lower() in MODEL_SUFFIXES
            )
        except OSError as err:
            raise StoreError(f"{self.folder}: cannot list: {err.strerror or err}") from err
        out = []
        for path in files:
            try:
                record = self.get(path.stem)
                out.append(
                    StoreEntry(
                        record.pallet_id, record.version, len(record.nominal), 0, record.updated_at
                    )
                )
            except StoreError as err:
                out.append(StoreEntry(path.stem, 0, 0, 0, from_timestamp(0.0), problem=str(err)))
        return out

    def _refuse(self, what: str) -> NoReturn:
        raise StoreReadOnlyError(
            f"{self.folder}: the folder store is read-only: cannot {what} "
            "(edit the files, or use the sqlite store)"
        )

    def import_models(
        self, models: Sequence[PalletModel], *, replace: bool = False
    ) -> list[ImportResult]:
        self._refuse("import models")

    def mark_picked(self, pallet_id: str, parcel_id: str, *, expected_version: int) -> PalletRecord:
        self._refuse("record a pick")

    def record_detection(
        self, pallet_id: str, detection: Detection, *, expected_version: int
    ) -> PalletRecord:
        self._refuse("record a detection")

    def delete(self, pallet_id: str, *, expected_version: int | None = None) -> None:
        self._refuse("delete a model")

    def close(self) -> None:
        pass

    def __enter__(self) -> YamlFolderStore:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
