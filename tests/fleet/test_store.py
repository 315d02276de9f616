"""ParquetRows (faultiso.fleet.store) writes what one whole table would, holding a batch at a time."""

from __future__ import annotations

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from faultiso.fleet import store
from faultiso.fleet.store import ParquetRows

SCHEMA = pa.schema([("name", pa.string()), ("value", pa.float64()), ("dates", pa.list_(pa.int64()))])


def _rows(n):
    return [{"name": f"u{i}", "value": None if i % 4 == 1 else i / 3, "dates": list(range(i % 3))} for i in range(n)]


@pytest.mark.parametrize("n", [0, 1, 3, 6, 7])
def test_row_groups_from_batches_are_those_of_one_table(tmp_path, monkeypatch, n):
    monkeypatch.setattr(store, "BATCH_ROWS", 2)  # row groups of 3 made of batches of 2 and 1
    with pq.ParquetWriter(tmp_path / "rows.parquet", SCHEMA, compression="zstd") as writer:
        out = ParquetRows(writer, SCHEMA, row_group=3)
        for row in _rows(n):
            out.add(row)
        out.close()
    assert out.written == n
    with pq.ParquetWriter(tmp_path / "table.parquet", SCHEMA, compression="zstd") as writer:
        writer.write_table(pa.Table.from_pylist(_rows(n), schema=SCHEMA), row_group_size=3)
    f = pq.ParquetFile(tmp_path / "rows.parquet")
    sizes = [f.metadata.row_group(i).num_rows for i in range(f.num_row_groups)]
    assert sizes == ([3] * (n // 3) + ([n % 3] if n % 3 else [])) or (n == 0 and sizes in ([], [0]))
    assert f.read().to_pylist() == _rows(n)
    if n:
        assert (tmp_path / "rows.parquet").read_bytes() == (tmp_path / "table.parquet").read_bytes()
