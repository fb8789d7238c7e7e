"""Our Parquet writer against pyarrow's reader, an independent implementation of the format.

Every column must read back bit for bit (NaN, infinities and -0.0 included, so the
comparison is of the raw bytes), with its name, its order, its unit as the field's ``unit``
metadata and the row count; ``read_metadata`` must accept the footer as it stands.
"""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from itsense_cosim.errors import ParameterError
from itsense_cosim.scenarios.parquet import write_parquet


def _columns(rows: int) -> dict:
    rng = np.random.default_rng(22)
    special = np.array([np.nan, np.inf, -np.inf, -0.0, 5e-324, np.finfo(float).max])
    columns = {"time": np.arange(rows) * 1e-3, "force": rng.normal(size=rows),
               "nan": np.full(rows, np.nan), "special": np.resize(special, rows)}
    # Enough columns for Thrift's long list header (15 items and more), one of them unitless.
    columns.update({f"signal_{i}": rng.normal(size=rows) * 10.0**i for i in range(16)})
    columns["contact_valid"] = (rng.random(rows) > 0.5).astype(bool)  # written as float64
    return columns


@pytest.mark.parametrize("rows", [1000, 1, 0])
def test_pyarrow_reads_every_column_back_bit_for_bit(tmp_path, rows):
    columns = _columns(rows)
    units = {"time": "s", "force": "N", "nan": "m/s", "special": "N·m"}
    path = tmp_path / "t.parquet"
    write_parquet(path, columns, units)
    meta = pq.read_metadata(path)
    assert (meta.num_rows, meta.num_columns, meta.num_row_groups) == (rows, len(columns), 1)
    table = pq.read_table(path)
    assert table.column_names == list(columns) and table.num_rows == rows
    for name, values in columns.items():
        back = table[name].to_numpy()
        assert back.dtype == np.float64, name
        assert back.tobytes() == np.asarray(values, dtype=float).tobytes(), name
        unit = table.schema.field(name).metadata[b"unit"].decode()
        assert unit == units.get(name, "1"), name
    # For readers without Arrow: the footer's own key-value metadata.
    assert json.loads(meta.metadata[b"units"]) == {n: units.get(n, "1") for n in columns}


def test_no_columns_is_an_empty_table(tmp_path):
    write_parquet(tmp_path / "t.parquet", {}, {})
    assert pq.read_table(tmp_path / "t.parquet").shape == (0, 0)


def test_pandas_gets_the_columns(tmp_path):
    """Through pandas (which reads with pyarrow), as a user of the file would."""
    import pandas as pd

    columns = _columns(50)
    write_parquet(tmp_path / "t.parquet", columns, {})
    frame = pd.read_parquet(tmp_path / "t.parquet")
    assert list(frame.columns) == list(columns)
    np.testing.assert_array_equal(frame.to_numpy(), np.column_stack(
        [np.asarray(v, dtype=float) for v in columns.values()]))


@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((5, 2))])
def test_a_column_of_another_shape_is_named(tmp_path, bad):
    with pytest.raises(ParameterError, match=r"t.parquet: column 'b' has shape .*, expected "
                                             r"\(5,\) as the first column"):
        write_parquet(tmp_path / "t.parquet", {"a": np.zeros(5), "b": bad}, {})
