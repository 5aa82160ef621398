"""Issue 17: ``ss2d sql`` fetched the whole result before printing (``select * from range(20000000)``
with the default ``--limit 40`` took 22 s and 5.1 GB), and one damaged lake Parquet made every
``ss2d sql`` end in a ``BinderException`` traceback from the refresh. Now the result streams (the
rows shown are fetched, the rest counted only with ``--count``), and a damaged partition is one
line naming the file and pointing at ``ss2d doctor`` and a re-ingest, exit 2."""

from __future__ import annotations

import duckdb
import pytest

from cli.main import main
from pipeline.warehouse import db
from pipeline import warehouse as W
from pipeline.paths import Warehouse
from tests.test_warehouse import make_lake

#: rows no full fetch could hold (16 GB of int64): a prompt answer shows that only the rows shown were read
HUGE = 2_000_000_000


@pytest.fixture()
def empty_wh(tmp_path):
    root = tmp_path / "wh"
    W.open_warehouse(Warehouse(root)).close()
    return root


@pytest.mark.timeout(120)
def test_a_huge_result_prints_its_first_rows_without_fetching_the_rest(empty_wh, tmp_path, capsys):
    f = tmp_path / "huge.sql"
    f.write_text(f"select range as i, range * 2 as j from range({HUGE});\n")
    assert main(["sql", "--file", str(f), "--warehouse", str(empty_wh), "--limit", "5"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split() == ["i", "j"]
    assert [line.split() for line in out[2:7]] == [[str(i), str(2 * i)] for i in range(5)]
    assert out[7].startswith("... more rows") and "--count" in out[7]
    assert len(out) == 8


@pytest.mark.timeout(120)
def test_count_counts_the_rest_as_it_streams(empty_wh, tmp_path, capsys):
    f = tmp_path / "some.sql"
    f.write_text("select * from range(3000000);\n")
    assert main(["sql", "--file", str(f), "--warehouse", str(empty_wh), "--limit", "3", "--count"]) == 0
    last = capsys.readouterr().out.splitlines()[-1]
    assert last == "... 2999997 more rows (3000000 in all; --all shows them)"


def test_all_and_csv_print_every_row(empty_wh, tmp_path, capsys):
    f = tmp_path / "q.sql"
    f.write_text("select range as i from range(5000) order by i;\n")
    assert main(["sql", "--file", str(f), "--warehouse", str(empty_wh), "--all"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [int(x) for x in out[2:-1]] == list(range(5000)) and out[-1] == "(5000 rows)"
    assert main(["sql", "--file", str(f), "--warehouse", str(empty_wh), "--csv"]) == 0
    assert capsys.readouterr().out.split() == ["i"] + [str(i) for i in range(5000)]
    assert main(["sql", "--file", str(f), "--warehouse", str(empty_wh), "--limit", "5000"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == "(5000 rows)"
    f.write_text("select 1 as a, 2 as a;\n")  # two columns of one name both print
    assert main(["sql", "--file", str(f), "--warehouse", str(empty_wh), "--csv"]) == 0
    assert capsys.readouterr().out.split() == ["a,a", "1,2"]
    assert main(["sql", "--file", str(f), "--warehouse", str(empty_wh)]) == 0
    assert capsys.readouterr().out.splitlines()[2].split() == ["1", "2"]


@pytest.fixture()
def lake(tmp_path):
    return make_lake(tmp_path / "wh", n_games=3, batches=("b1",))


def _overwrite(path) -> None:
    """What the issue's ``COPY (select 1 as x) TO <lake file>`` did to a game's Parquet."""
    duckdb.sql(f"copy (select 1 as x) to {db.quote_path(path)} (format parquet)")


@pytest.mark.parametrize("which", [0, -1])
def test_a_damaged_partition_is_one_line_naming_it(lake, capsys, which):
    b, g = W.lake_games(lake)[which]
    bad = lake.frames_file(b, g)
    _overwrite(bad)
    rc = main(["sql", "pos_count_distribution", "--warehouse", str(lake.root)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert str(bad) in err and "ss2d doctor" in err and "ingest" in err, err


def test_a_truncated_partition_is_named_too(lake, capsys):
    W.open_warehouse(lake).close()  # the cells are built; the damage comes after
    b, g = W.lake_games(lake)[1]
    bad = lake.frames_file(b, g)
    bad.write_bytes(bad.read_bytes()[:1000])
    rc = main(["sql", "unknown_share", "--warehouse", str(lake.root)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and str(bad) in err and "ss2d doctor" in err, err
    rc = main(["sql", "unknown_share", "--warehouse", str(lake.root), "--no-refresh"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and str(bad) in err, err
