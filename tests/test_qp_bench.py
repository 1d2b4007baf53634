"""The QP benchmark runs end to end on a tiny configuration and writes its records."""

import json

from slidebal.qp import bench

KEYS = {"part", "device", "batch", "dtype", "rate", "compile_s", "wall_s", "iterations", "converged_fraction"}


def test_main_prints_a_table_and_writes_json_lines(tmp_path, capsys):
    out = tmp_path / "qp.jsonl"
    records = bench.main(["--batches", "3", "--dtypes", "float64", "--repeats", "1",
                          "--reference-count", "2", "--json", str(out)])
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert lines == records and len(records) == 2
    for record in records:
        assert KEYS <= set(record) and record["part"] == "qp" and record["rate"] > 0
        assert record["converged_fraction"] == 1.0
    assert records[0]["batch"] == 3 and records[0]["dtype"] == "float64" and records[0]["solver"] == "jax-ipm"
    assert records[1]["solver"] == "clarabel"
    assert "jax-ipm" in capsys.readouterr().out
