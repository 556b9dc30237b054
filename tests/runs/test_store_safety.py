"""A sweep's store under the things that happen to it: the sweep's parent killed (its workers go
with it, --resume works at once), the lock file deleted under a running sweep (a second writer
is still refused), the store deleted mid-sweep (an error, its points written back), records
damaged on disk (exit 2 naming file and line), repeated --overwrite (no backup replaced)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mbxval.comparisons.runs.locks import LockError
from mbxval.comparisons.runs.sweep import Store, StoreError, StoreLost

CLI = [sys.executable, "-m", "mbxval.comparisons.cli"]
GRID = ["basins", "paper-q07885-green", "--resolution", "10", "--exponent-periods", "0", "--quiet"]
CELLS = 100
SMALL = ["basins", "paper-q07885-green", "--resolution", "2", "--exponent-periods", "0", "--quiet",
         "--workers", "1"]
linux = pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs /proc")


def _records(store: Path) -> int:
    try:  # the output check creates the store and removes it again before the sweep begins
        data = store.read_bytes()
    except FileNotFoundError:
        return 0
    return max(sum(1 for line in data.split(b"\n") if line.strip()) - 1, 0)


def _start(store: Path, *extra):
    return subprocess.Popen([*CLI, *GRID, "--store", str(store), *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for_records(proc, store: Path, n: int, timeout: float = 120.0) -> int:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            pytest.fail(f"the sweep ended before {n} points were stored: {proc.stderr.read()}")
        if (got := _records(store)) >= n:
            return got
        time.sleep(0.01)
    proc.kill()
    pytest.fail(f"fewer than {n} points stored after {timeout} s")


def _workers(pid: int) -> list[int]:
    kids = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        kids += [int(k) for k in (task / "children").read_text().split()]
    out = []
    for k in kids:
        try:
            if b"spawn_main" in Path(f"/proc/{k}/cmdline").read_bytes():
                out.append(k)
        except OSError:
            pass
    return out


def _running(pid: int) -> bool:
    """Alive and not a zombie (a container's init may never reap an orphan)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] != "Z"


def _sweep(store: Path, *extra, timeout=300):
    return subprocess.run([*CLI, *SMALL, "--store", str(store), *extra], capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.slow
@linux
def test_a_killed_parent_takes_its_workers_along_and_resume_works_at_once(tmp_path):
    store = tmp_path / "k.jsonl"
    proc = _start(store, "--workers", "2")
    _wait_for_records(proc, store, 3)
    workers = _workers(proc.pid)
    assert len(workers) == 2, workers
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    end = time.monotonic() + 10.0
    while any(_running(w) for w in workers) and time.monotonic() < end:
        time.sleep(0.05)
    assert not [w for w in workers if _running(w)], "workers outlived their killed parent"
    kept = _records(store)
    start = time.monotonic()
    resumed = subprocess.Popen([*CLI, *GRID, "--store", str(store), "--resume", "--json", "--workers", "2"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # working within seconds: not refused by a leftover lock, and storing new points
    _wait_for_records(resumed, store, kept + 1, timeout=60.0)
    assert time.monotonic() - start < 60.0
    out, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    res = json.loads(out)
    assert res["sweep"]["reused"] == kept and res["sweep"]["ran"] + kept == CELLS


@pytest.mark.slow
def test_deleting_the_lock_file_admits_no_second_writer(tmp_path):
    store = tmp_path / "l.jsonl"
    proc = _start(store, "--workers", "1")
    _wait_for_records(proc, store, 2)
    lock = store.with_name(store.name + ".lock")
    assert json.loads(lock.read_text())["pid"] == proc.pid  # the lock names its owner
    lock.unlink()
    # the first writer is held still while the second starts (it holds the store's flock, as a
    # running sweep does): on a fast machine it could otherwise finish its 100 cells before
    # the second process has imported mbxval, and the second would resume a finished store
    os.kill(proc.pid, signal.SIGSTOP)
    try:
        second = subprocess.run([*CLI, *GRID, "--store", str(store), "--resume", "--workers", "1"],
                                capture_output=True, text=True, timeout=120)
    finally:
        os.kill(proc.pid, signal.SIGCONT)
    assert second.returncode == 2, second.stderr
    assert "in use by another process" in second.stderr and len(second.stderr.strip().splitlines()) == 1
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert _records(store) == CELLS  # the first writer's store is whole


@pytest.mark.slow
def test_a_store_deleted_mid_sweep_is_an_error_and_its_points_are_written_back(tmp_path):
    store = tmp_path / "v.jsonl"
    proc = _start(store, "--workers", "1")
    _wait_for_records(proc, store, 3)
    store.unlink()
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 3 and "was deleted while the sweep ran" in err, err
    assert len(err.strip().splitlines()) == 1 and "--resume" in err
    kept = _records(store)
    assert kept >= 3
    again = subprocess.run([*CLI, *GRID, "--store", str(store), "--resume", "--json", "--workers", "1"],
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert json.loads(again.stdout)["sweep"]["reused"] == kept


def _damage(path: Path, n: int, change) -> None:
    lines = path.read_text().splitlines()
    row = json.loads(lines[n - 1])
    new = change(row)
    lines[n - 1:n] = [json.dumps(r) for r in (new if isinstance(new, list) else [new])]
    path.write_text("\n".join(lines) + "\n")


def _drop(field):
    def change(row):
        del row["record"][field]
        return row
    return change


def _as_string(field):
    def change(row):
        row["record"][field] = str(row["record"][field])
        return row
    return change


def _duplicate_other(row):
    other = json.loads(json.dumps(row))
    other["record"]["periods_run"] += 1
    return [row, other]


@pytest.mark.parametrize("change,line,words", [
    (_drop("kind"), 3, "field kind: missing"),
    (_drop("periods_run"), 2, "field periods_run: missing"),
    (_as_string("periods_run"), 4, "field periods_run: expected an integer, got '"),
    (_as_string("impacts_per_period"), 5, "field impacts_per_period: expected a number"),
    (_duplicate_other, 3, "again, with another record than on line 3"),
])
def test_a_damaged_record_is_exit_2_naming_file_and_line(tmp_path, change, line, words):
    store = tmp_path / "d.jsonl"
    assert _sweep(store).returncode == 0 and _records(store) == 4
    _damage(store, line, change)
    before = store.read_bytes()
    bad = _sweep(store, "--resume")
    lines = bad.stderr.strip().splitlines()
    assert bad.returncode == 2 and len(lines) == 1, bad.stderr
    where = f"{store}:{line + 1 if change is _duplicate_other else line}"
    assert where in lines[0] and words in lines[0], lines[0]
    assert store.read_bytes() == before  # refused before any work: the store is untouched


def test_an_identical_repeated_line_is_harmless(tmp_path):
    path = tmp_path / "r.jsonl"
    with Store(path, study="t", config={}) as st:
        st.add("a", {"v": 1})
    lines = path.read_text().splitlines()
    path.write_text("\n".join([*lines, lines[1]]) + "\n")
    with Store(path, study="t", config={}, resume=True) as st:
        assert st.done == {"a": {"v": 1}}


def test_overwrite_never_replaces_a_backup(tmp_path):
    path = tmp_path / "o.jsonl"
    with Store(path, study="t", config={}) as st:
        for i in range(4):
            st.add(f"k{i}", {"i": i})
    with Store(path, study="t", config={}, overwrite=True) as st:  # the complete store -> .old
        assert st.backup == path.with_name("o.jsonl.old")
        st.add("k0", {"i": 0})  # ... and this run stops early: a partial store
    with Store(path, study="t", config={}, overwrite=True) as st:
        assert st.backup == path.with_name("o.jsonl.old.2")
    assert _records(path.with_name("o.jsonl.old")) == 4
    assert _records(path.with_name("o.jsonl.old.2")) == 1
    with pytest.raises(StoreError, match="resume and overwrite"):
        Store(path, study="t", config={}, resume=True, overwrite=True)


def test_a_store_that_vanishes_is_written_back(tmp_path):
    path = tmp_path / "g.jsonl"
    st = Store(path, study="t", config={"a": 1})
    st.add("k1", {"v": 1})
    path.unlink()
    with pytest.raises(StoreLost, match="was deleted while the sweep ran.*2 finished points"):
        st.add("k2", {"v": 2})
    st.close()
    with Store(path, study="t", config={"a": 1}, resume=True) as again:
        assert again.done == {"k1": {"v": 1}, "k2": {"v": 2}}


def test_a_replaced_store_is_saved_beside_it(tmp_path):
    path = tmp_path / "p.jsonl"
    st = Store(path, study="t", config={})
    st.add("k1", {"v": 1})
    path.unlink()
    path.write_text("someone else's file\n")
    with pytest.raises(StoreLost, match="replaced by another file"):
        st.add("k2", {"v": 2})
    st.close()
    assert path.read_text() == "someone else's file\n"
    assert _records(path.with_name("p.jsonl.recovered")) == 2


def test_the_lock_records_its_owner_and_a_dead_owner_is_taken_over(tmp_path):
    path = tmp_path / "s.jsonl"
    with Store(path, study="t", config={}):
        owner = json.loads(path.with_name("s.jsonl.lock").read_text())
        assert owner["pid"] == os.getpid() and owner["host"] and owner["since"]
    # a lock file left by a process that died (no flock held): taken over
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    record = dict(owner, pid=int(dead.stdout), process_start=None)
    path.with_name("s.jsonl.lock").write_text(json.dumps(record))
    with Store(path, study="t", config={}, resume=True) as st:
        assert st.done == {}


@linux
def test_a_lock_held_by_leftovers_of_a_dead_owner_names_them(tmp_path):
    path = tmp_path / "h.jsonl"
    lock = path.with_name("h.jsonl.lock")
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    import socket
    lock.write_text(json.dumps({"pid": int(dead.stdout), "host": socket.gethostname(), "since": "then",
                                "process_start": None, "command": "mbxval basins"}))
    holder = subprocess.Popen([sys.executable, "-c", "import fcntl, sys, time\n"
                               f"fh = open({str(lock)!r}, 'a'); fcntl.flock(fh, fcntl.LOCK_EX)\n"
                               "print('held', flush=True); time.sleep(60)"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(LockError, match=rf"processes {holder.pid} left over from mbxval process "
                                            rf"{int(dead.stdout)}.*no longer running"):
            Store(path, study="t", config={})
    finally:
        holder.kill()
        holder.wait()
