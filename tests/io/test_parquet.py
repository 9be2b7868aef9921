"""`cs export --table-format parquet`: the CSV's columns, typed, and the same values as the CSV when read
back through pyarrow (the CSV read back by our own reader is the reference)."""

from __future__ import annotations

import builtins
from pathlib import Path

import numpy as np
import pytest
from tests.cli_run import cs

from collision_sensing.core.types import SAMPLE_COLUMNS
from collision_sensing.errors import OutputError
from collision_sensing.io import tables
from collision_sensing.io.tables import read_samples_csv, write_samples_csv, write_samples_parquet

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


def _as_csv_values(path: Path) -> dict[str, np.ndarray]:
    """A Parquet table as `read_samples_csv` gives the CSV: t_ns int64, floats with NaN for
    null, contact bool, link str with '' for null."""
    tab = pq.read_table(path)
    out: dict[str, np.ndarray] = {}
    for name in tab.column_names:
        col = tab.column(name).combine_chunks()
        if name == "t":
            out["t_ns"] = col.cast(pa.int64()).to_numpy()
        elif name == "link":
            out[name] = np.array(
                ["" if v is None else v for v in col.cast(pa.string()).to_pylist()], dtype=object
            )
        elif name == "contact":
            out[name] = col.to_numpy(zero_copy_only=False).astype(bool)
        else:
            out[name] = col.to_numpy(zero_copy_only=False).astype(float)  # null -> NaN
    return out


def _arrays(n: int, seed: int = 3) -> dict:
    rng = np.random.default_rng(seed)
    t = 1_700_000_000_123_456_789 + np.cumsum(rng.integers(900_000, 1_100_000, size=n))
    t[:3] = [-1, 0, 1_000_000_001]  # a negative stamp, zero, one past a second
    contact = rng.random(n) < 0.4
    pt = np.where(contact[:, None], rng.normal(size=(n, 3)) * 10.0 ** rng.integers(-9, 9), np.nan)
    fo = np.where(contact[:, None], rng.normal(size=(n, 3)), np.nan)
    wr = rng.normal(size=(n, 6)) * np.exp(rng.normal(size=(n, 6)) * 6)
    wr[5] = [0.1, 1e-5, 1e16, -0.0, 5e-324, 1.7976931348623157e308]
    ex = rng.normal(size=(n, 6))
    ex[7, 2] = np.nan  # a NaN where the CSV writes an empty field
    links = np.where(contact, "forearm_link", "")
    return {
        "t_ns": t,
        "wrench": wr,
        "ext_wrench": ex,
        "contact": contact,
        "link": links,
        "point": pt,
        "force": fo,
    }


def test_parquet_round_trips_to_the_csv_values(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(tables, "SAMPLE_ROWS_PER_PIECE", 700)  # several row groups
    a = _arrays(2500)
    c = write_samples_csv(tmp_path / "s.csv", **a)
    p = write_samples_parquet(tmp_path / "s.parquet", **a)
    ref = read_samples_csv(c)
    got = _as_csv_values(p)
    assert list(ref) == list(got) == ["t_ns", *SAMPLE_COLUMNS[1:]]
    for k in ref:
        np.testing.assert_array_equal(got[k], ref[k], err_msg=k)  # NaN == NaN here, bit-exact
    # and against the arrays written (independent of either reader)
    np.testing.assert_array_equal(got["t_ns"], a["t_ns"])
    np.testing.assert_array_equal(got["fz"], a["wrench"][:, 2])
    assert np.signbit(got["tx"][5]) and got["fx"][5] == 0.1  # -0.0 and 0.1 exact
    tab = pq.read_table(p)
    assert pq.ParquetFile(p).metadata.num_row_groups == 4
    types = {f.name: f.type for f in tab.schema}
    assert types["t"] == pa.timestamp("ns")
    assert types["contact"] == pa.bool_()
    assert pa.types.is_dictionary(types["link"])
    assert all(
        types[c] == pa.float64() for c in SAMPLE_COLUMNS if c not in ("t", "contact", "link")
    )
    # what the CSV leaves empty is null, not NaN: the localisation out of contact
    assert tab.column("point_x").null_count == int((~a["contact"]).sum())
    assert tab.column("link").null_count == int((~a["contact"]).sum())


def test_cs_export_parquet_equals_cs_export_csv(tmp_path: Path) -> None:
    log = SAMPLES / "paper_static.mcap"
    code, out, err = cs("export", str(log), "-o", str(tmp_path / "a.csv"))
    assert code == 0, err
    code, out, err = cs(
        "export", str(log), "-o", str(tmp_path / "a.pq"), "--table-format", "parquet"
    )
    assert code == 0, err
    assert "6000 rows" in out
    ref = read_samples_csv(tmp_path / "a.csv")
    got = _as_csv_values(tmp_path / "a.pq")
    for k in ref:
        np.testing.assert_array_equal(got[k], ref[k], err_msg=k)
    assert 0.1 < got["contact"].mean() < 0.3  # four contacts of 200-330 ms in 6 s
    # the format from the name
    code, out, err = cs("export", str(log), "-o", str(tmp_path / "b.parquet"))
    assert code == 0, err
    assert pq.read_table(tmp_path / "b.parquet").num_rows == 6000
    # the spelling, --format, is the same option; the named format wins over the suffix
    code, out, err = cs("export", str(log), "-o", str(tmp_path / "c.dat"), "--format", "parquet")
    assert code == 0, err
    assert pq.read_table(tmp_path / "c.dat").num_rows == 6000


def test_missing_pyarrow_is_one_clear_line(tmp_path: Path, monkeypatch) -> None:
    real = builtins.__import__

    def no_pyarrow(name, *args, **kwargs):  # type: ignore[no-untyped-def]
        if name == "pyarrow" or name.startswith("pyarrow."):
            raise ImportError("No module named 'pyarrow'")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pyarrow)
    with pytest.raises(OutputError, match=r"collision-sensing\[parquet\]"):
        tables.require_pyarrow()
    out = tmp_path / "x.parquet"
    code, _, err = cs("export", str(SAMPLES / "paper_static.mcap"), "-o", str(out))
    assert code == 1
    assert "pip install 'collision-sensing[parquet]'" in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()
