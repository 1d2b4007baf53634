"""The result store of one sweep folder: append-only, safe against a kill at any point.

Layout of a sweep folder:
    parts/part-<hash>.parquet   one file per finished batch (its rows), the only source of truth;
                                its metadata holds the origin of its rows (what determines them)
    damaged/                    parts set aside by `slidebal sweep --repair`
    cells.parquet, cells.csv    all cells in grid order, rebuilt from parts/ at the end of a run
    config.resolved.json        the resolved config and provenance of the last run
    .lock                       held (flock) while a run writes, so two runs never interleave

Every file is written under a temporary name, flushed to disk and atomically renamed, so a reader
(or a resumed run) sees either the whole file or none of it. A batch's cells are stored exactly
when its part file exists: resuming skips those ids, so no cell is lost and none is written twice.
A part's origin (`origin`: plant, backend, settings, slidebal version) is compared with the run's
before its cells are reused, so no lost or edited file can mix the rows of two sweeps.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import hashlib
import json
import os
import pathlib
import tempfile
from typing import Callable, Iterator, Sequence

import pandas as pd
import pyarrow
import pyarrow.parquet

from slidebal.errors import InputError, first_line

PARTS = "parts"
CELLS = "cells"
RESOLVED = "config.resolved.json"
DAMAGED = "damaged"
ORIGIN = b"slidebal.origin"  # key of a part's metadata: origin_text(...)
_TEMPORARY = ".tmp-"  # prefix of files not yet renamed into place


def atomic_write(path: pathlib.Path, write: Callable[[pathlib.Path], None]) -> None:
    """write(temporary path), flush it to disk, then rename it to `path` in one step."""
    temporary = path.with_name(_TEMPORARY + path.name)
    write(temporary)
    with open(temporary, "rb+") as f:
        os.fsync(f.fileno())
    os.replace(temporary, path)
    directory = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory)  # makes the rename itself durable
    finally:
        os.close(directory)


def check_writable(folder: pathlib.Path) -> None:
    """Raise InputError unless `folder` is, or can be created as, a writable folder. Writes nothing."""
    existing = folder
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise InputError(f"{folder}: cannot be created, {existing} is a file; choose another --out folder")
    try:
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as e:
        raise InputError(f"{folder}: not writable ({e.strerror}); choose another --out folder") from None


def origin_text(origin: dict) -> str:
    """The canonical text of an origin (what determines a part's rows) and its hash:
    '{"hash": ..., "origin": {...}}'."""
    canonical = json.dumps(origin, sort_keys=True, separators=(",", ":"))
    return json.dumps({"hash": hashlib.sha256(canonical.encode()).hexdigest(), "origin": origin}, sort_keys=True)


@dataclasses.dataclass
class Contents:
    """What a folder's parts hold, read from their files."""

    ids: dict[str, pathlib.Path]  # cell id -> the part storing it
    origins: dict[pathlib.Path, dict | None]  # part -> origin_text's record (None: stored without one)
    damaged: dict[pathlib.Path, str]  # part -> what is wrong with it (unreadable, or its cells stored before)


@contextlib.contextmanager
def locked(folder: pathlib.Path, writer: str) -> Iterator[None]:
    """Create `folder` and hold its lock (.lock) while a run (a `writer`: sweep, tune) writes there;
    InputError if another holds it. Leftovers of a killed run's atomic writes go."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".lock", "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError(f"{folder}: another {writer} is writing here; wait for it or choose another --out folder") from None
        for leftover in folder.glob(_TEMPORARY + "*"):
            leftover.unlink()
        yield


class ResultStore:
    def __init__(self, folder: pathlib.Path):
        self.folder = pathlib.Path(folder)
        self.parts = self.folder / PARTS

    def part_files(self) -> list[pathlib.Path]:
        return sorted(self.parts.glob("part-*.parquet"))

    def contents(self) -> Contents:
        """Every part's cell ids and origin; a part that cannot be read, or that stores a cell an
        earlier part (in name order) stores too, is damaged and contributes nothing."""
        contents = Contents({}, {}, {})
        for path in self.part_files():
            try:
                part = pyarrow.parquet.ParquetFile(path)
                ids = part.read(columns=["cell_id"]).column("cell_id").to_pylist()
                origin = (part.schema_arrow.metadata or {}).get(ORIGIN)
                origin = None if origin is None else json.loads(origin)
                if origin is not None and not (isinstance(origin, dict) and {"hash", "origin"} <= set(origin)):
                    raise ValueError(f"its metadata {ORIGIN.decode()} is not an origin record")
            except (OSError, ValueError, KeyError, pyarrow.ArrowException) as e:
                contents.damaged[path] = f"unreadable: {first_line(e)}"
                continue
            twice = next((i for i in ids if i in contents.ids), None)
            if twice is not None:
                contents.damaged[path] = f"stores cell {twice}, which {contents.ids[twice].name} stores too"
                continue
            contents.ids |= dict.fromkeys(ids, path)
            contents.origins[path] = origin
        return contents

    def clear(self) -> None:
        """Delete every part: no cell is stored any more."""
        for path in self.part_files():
            path.unlink()

    def set_aside(self, parts: Sequence[pathlib.Path]) -> None:
        """Move `parts` into damaged/, so their cells count as not stored."""
        if parts:
            (self.folder / DAMAGED).mkdir(exist_ok=True)
        for path in parts:
            os.replace(path, self.folder / DAMAGED / path.name)

    @contextlib.contextmanager
    def writing(self) -> Iterator[ResultStore]:
        """Create the folder and hold its lock while a run writes; leftovers of a killed run go."""
        self.parts.mkdir(parents=True, exist_ok=True)
        with locked(self.folder, "sweep"):
            for leftover in self.parts.glob(_TEMPORARY + "*"):
                leftover.unlink()
            yield self

    def write_resolved(self, resolved: dict) -> None:
        text = json.dumps(resolved, indent=2, default=str)
        atomic_write(self.folder / RESOLVED, lambda path: path.write_text(text))

    def write_batch(self, rows: pd.DataFrame, origin: str) -> pathlib.Path:
        """Store one finished batch's rows as a new part file, with their origin (origin_text)."""
        name = hashlib.sha256("\n".join(rows["cell_id"]).encode()).hexdigest()[:16]
        path = self.parts / f"part-{name}.parquet"
        table = pyarrow.Table.from_pandas(rows, preserve_index=False)
        table = table.replace_schema_metadata((table.schema.metadata or {}) | {ORIGIN: origin.encode()})
        atomic_write(path, lambda p: pyarrow.parquet.write_table(table, p))
        return path

    def consolidate(self, order: Sequence[str]) -> pd.DataFrame:
        """All stored rows of the cells `order` names, in that order, written to cells.parquet and .csv."""
        stored = pd.concat([pd.read_parquet(p) for p in self.part_files()], ignore_index=True)
        if stored["cell_id"].duplicated().any():
            raise RuntimeError(f"{self.folder}: a cell is stored twice; two runs wrote here without the lock")
        stored = stored.set_index("cell_id")
        missing = pd.Index(order).difference(stored.index)
        if len(missing):
            raise RuntimeError(f"{self.folder}: {len(missing)} cells are not stored (e.g. {missing[0]})")
        cells = stored.loc[list(order)].reset_index()
        atomic_write(self.folder / f"{CELLS}.parquet", lambda p: cells.to_parquet(p, index=False))
        atomic_write(self.folder / f"{CELLS}.csv", lambda p: cells.to_csv(p, index=False))
        return cells
