"""``pse_taichi.io.ResultTable``: the appendable, resumable CSV table of ``pse sweep`` and
``pse design`` (rows appended as they finish, resumed after a kill, rewritten in order)."""
import csv
import os
import signal
import subprocess
import sys
import textwrap

import pytest

from pse_taichi.analysis import design as dz
from pse_taichi.analysis import sweep
from pse_taichi.io import ResultTable, TableError, read_result_table

COLUMNS = ["key", "x", "status", "message"]


def _row(k: str, x: float, status: str = "completed", message: str = "") -> dict:
    return {"key": k, "x": x, "status": status, "message": message}


def test_rows_are_in_the_file_as_they_come_and_finish_rewrites_them_in_order(tmp_path):
    path = tmp_path / "t.csv"
    t = ResultTable(path, COLUMNS, "key", order={"a": 0, "b": 1, "c": 2}.__getitem__)
    assert path.read_bytes() == b"key,x,status,message\r\n"
    t.add(_row("c", 0.1 + 0.2, message='a "quoted", two-line\nmessage'))
    t.add(_row("a", 1e-300))
    # before finish: another reader sees every row added, in the order they came
    assert [r["key"] for r in csv.DictReader(path.open(newline=""))] == ["c", "a"]
    t.add(_row("b", -0.0))
    before = path.open(newline="")         # a reader of the appended file, open across the rewrite
    t.finish()
    rows = list(csv.DictReader(path.open(newline="")))
    assert [r["key"] for r in rows] == ["a", "b", "c"]
    # floats at full precision (str: the shortest repr that reads back the same float)
    assert float(rows[2]["x"]) == 0.1 + 0.2 and rows[0]["x"] == "1e-300" and rows[1]["x"] == "-0.0"
    assert rows[2]["message"] == 'a "quoted", two-line\nmessage'
    # replaced by a rename, not rewritten in place: the open reader still has the old file whole
    assert [r["key"] for r in csv.DictReader(before)] == ["c", "a", "b"]
    assert [f.name for f in tmp_path.iterdir()] == ["t.csv"]       # no temporary left


def test_a_table_not_resumed_starts_empty(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("key,x,status,message\r\nold,1,completed,\r\n")
    t = ResultTable(path, COLUMNS, "key")
    assert t.rows == {} and path.read_bytes() == b"key,x,status,message\r\n"


@pytest.mark.parametrize("cut", ["mid-row", "in an open quote", "before the line end"])
def test_resume_after_a_cut_last_row_keeps_the_whole_rows_byte_for_byte(tmp_path, cut):
    path = tmp_path / "t.csv"
    t = ResultTable(path, COLUMNS, "key", quoting=csv.QUOTE_NONNUMERIC)
    t.extend([_row("a", 0.1 + 0.2), _row("b", 2.5e-17, message="x, y")])
    whole = path.read_bytes()
    last = {"mid-row": b'"c",0.12', "in an open quote": b'"c",1.0,"completed","first line\r\n',
            "before the line end": b'"c",1.0,"completed",""\r'}[cut]
    path.write_bytes(whole + last)
    t = ResultTable(path, COLUMNS, "key", resume=True, quoting=csv.QUOTE_NONNUMERIC)
    assert list(t.rows) == ["a", "b"] and float(t.rows["a"]["x"]) == 0.1 + 0.2
    assert path.read_bytes() == whole                     # the cut row gone, the others as they were
    t.add(_row("c", 3.0))
    t.finish()
    assert path.read_bytes() == whole + b'"c",3.0,"completed",""\r\n'


def test_resume_keeps_the_done_rows_by_the_callers_key_a_later_row_winning(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("key,x,status,message\na,1,completed,\nb,2,error,boom\na,3,completed,\nc,4,,\n")
    done = read_result_table(path, COLUMNS, "key", done=lambda r: r["status"] == "completed")
    assert {k: r["x"] for k, r in done.items()} == {"a": "3"}
    by_x = read_result_table(path, COLUMNS, lambda r: float(r["x"]))
    assert list(by_x) == [1.0, 2.0, 3.0, 4.0]


@pytest.mark.parametrize("header, says", [
    ("key,x,status", "no 'message' column"),
    ("key,x,status,message,y,z", "'y', 'z' columns not expected"),
    ("x,key,status,message", "its columns in another order"),
    ("notes", "no 'key', 'x', 'status', 'message' columns; 'notes' column not expected"),
])
def test_a_table_of_other_columns_is_refused_in_one_line_and_left_alone(tmp_path, header, says):
    path = tmp_path / "t.csv"
    path.write_text(header + "\n")
    before = path.read_bytes()
    with pytest.raises(TableError) as err:
        ResultTable(path, COLUMNS, "key", resume=True, what="sweep table")
    assert str(err.value) == f"{path} is not a sweep table ({says})"
    assert path.read_bytes() == before


def test_only_the_required_columns_are_checked_where_asked(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("key,x,extra\na,1,e\n")
    t = ResultTable(path, COLUMNS, "key", resume=True, required=("key",))
    assert path.read_bytes() == b"key,x,status,message\r\na,1,,\r\n"   # rewritten in this table's columns
    assert list(t.rows) == ["a"]
    path.write_text("k,x\n")
    with pytest.raises(TableError, match=r"t.csv is not a result table \(no 'key' column\)$"):
        read_result_table(path, COLUMNS, "key", required=("key",))


def test_a_binary_file_or_a_bad_key_is_a_one_line_error(tmp_path):
    path = tmp_path / "b.csv"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff\n")
    with pytest.raises(TableError, match=r"b.csv is not a sweep table \(not a text file\)$"):
        read_result_table(path, COLUMNS, "key", what="sweep table")
    path.write_text("a note without a line end")
    with pytest.raises(TableError, match=r"b.csv is not a table \(no whole header line\)$"):
        read_result_table(path, COLUMNS, "key", what="table")
    path.write_text("key,x,status,message\na,oops,completed,\n")
    with pytest.raises(TableError, match=r"is not a table \(data row 1: could not convert string to float: 'oops'\)"):
        read_result_table(path, COLUMNS, lambda r: float(r["x"]), what="table")


def test_a_writer_killed_outright_leaves_every_row_it_added(tmp_path):
    """A real process adds three rows and is SIGKILLed: the table resumes with all three."""
    path = tmp_path / "t.csv"
    script = textwrap.dedent(f"""
        import os, signal
        from pse_taichi.io import ResultTable
        t = ResultTable({str(path)!r}, {COLUMNS!r}, "key")
        for i in range(3):
            t.add({{"key": f"k{{i}}", "x": i / 7, "status": "completed", "message": ""}})
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=120)
    assert p.returncode == -signal.SIGKILL, p.stderr
    t = ResultTable(path, COLUMNS, "key", resume=True)
    assert {k: float(r["x"]) for k, r in t.rows.items()} == {f"k{i}": i / 7 for i in range(3)}


def test_the_sweep_table_names_the_file_and_the_columns(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("run,status\n")
    with pytest.raises(sweep.SweepError, match=r"^--resume: .*s.csv is not a sweep table \(no 'key' column\)$"):
        sweep.read_table(path)
    path.write_text("key,status\n")
    assert sweep.read_table(path) == {}
    with pytest.raises(sweep.SweepError, match=r"is not a sweep table \(no 'x', 'message' columns\)$"):
        sweep.read_table(path, ["key", "x", "status", "message"])


def test_a_design_table_cut_mid_row_resumes_and_another_designs_table_is_refused(tmp_path):
    prob = dz.make_problem("single", ["climber.1.decel=0.002:0.05"], ["climber.1.accel=0.05"], dt=4.0)
    path = tmp_path / "c.csv"
    rows = [dz._csv_row(prob, n, 0, {"x": [x], "score": 1.0 + x, "feasible": True, "measures": {}})
            for n, x in enumerate([0.1 + 0.2, 1 / 3], start=1)]
    t = dz.open_table(prob, path, resume=False)
    t.extend(rows)
    with path.open("ab") as f:
        f.write(b'3,0,"0.0123')                           # a writer killed mid-row
    done = dz.read_table(prob, path)
    assert list(done) == [(0.1 + 0.2,), (1 / 3,)]          # keyed by the parameters at full precision
    other = dz.make_problem("single", ["climber.1.delay=0:100"], ["climber.1.accel=0.05"], dt=4.0)
    with pytest.raises(dz.DesignError) as err:
        dz.open_table(other, path, resume=True)
    assert str(err.value) == (f"--resume: {path} is not a table of this design (no 'climber.1.delay' column; "
                              "'climber.1.decel' column not expected)")
    assert os.path.getsize(path) > 0 and path.read_bytes().endswith(b'"0.0123')      # left as it was
