import os

import pandas as pd
import pytest

from slidebal import store
from slidebal.errors import InputError


ORIGIN = store.origin_text({"plant": "fake"})


def rows(ids):
    return pd.DataFrame({"cell_id": ids, "value": range(len(ids))})


def test_atomic_write_leaves_the_old_file_or_the_new_one(tmp_path):
    target = tmp_path / "a.txt"
    store.atomic_write(target, lambda p: p.write_text("old"))

    def broken(path):
        path.write_text("half")
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        store.atomic_write(target, broken)
    assert target.read_text() == "old"


def test_parts_are_stored_consolidated_in_order_and_never_twice(tmp_path):
    results = store.ResultStore(tmp_path / "out")
    with results.writing():
        results.write_batch(rows(["b", "c"]), ORIGIN)
        results.write_batch(rows(["a"]), ORIGIN)
        assert set(results.contents().ids) == {"a", "b", "c"}
        cells = results.consolidate(["a", "b", "c"])
        assert list(cells["cell_id"]) == ["a", "b", "c"]
        assert pd.read_csv(tmp_path / "out" / "cells.csv")["cell_id"].tolist() == ["a", "b", "c"]
        results.write_batch(rows(["a", "d"]), ORIGIN)
        with pytest.raises(RuntimeError, match="stored twice"):
            results.consolidate(["a", "b", "c"])


def test_leftover_temporary_files_are_ignored_then_removed(tmp_path):
    results = store.ResultStore(tmp_path)
    results.parts.mkdir()
    rows(["x"]).to_parquet(results.parts / ".tmp-part-0.parquet")
    assert results.contents().ids == {}
    with results.writing():
        assert list(results.parts.iterdir()) == []


def test_one_writer_at_a_time(tmp_path):
    results = store.ResultStore(tmp_path)
    with results.writing():
        with pytest.raises(InputError, match="another sweep is writing here"):
            with store.ResultStore(tmp_path).writing():
                pass


def test_unwritable_folders_are_refused_without_writing(tmp_path):
    (tmp_path / "file").write_text("")
    with pytest.raises(InputError, match="is a file; choose another --out folder"):
        store.check_writable(tmp_path / "file" / "out")
    store.check_writable(tmp_path / "new" / "deeper")
    assert sorted(os.listdir(tmp_path)) == ["file"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_read_only_folders_are_refused(tmp_path):
    tmp_path.chmod(0o500)
    try:
        with pytest.raises(InputError, match="not writable"):
            store.check_writable(tmp_path / "out")
    finally:
        tmp_path.chmod(0o700)
