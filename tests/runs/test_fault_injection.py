"""Finished work is never lost: an interrupted serial sweep and a sweep whose worker is killed keep
every finished point in their store, and --resume reuses them."""
from __future__ import annotations

import functools
import json
import operator
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

GRID = ["basins", "paper-q07885-green", "--resolution", "10", "--exponent-periods", "0", "--quiet"]
CELLS = 100  # the 10 x 10 grid above: long enough (about 1 s) to interrupt in its middle
#: the serial sweep's grid: 20 x 20 (about 4 s here), so that the interrupt sent after its first
#: points lands well inside it
SERIAL = ["--resolution", "20"]
SERIAL_CELLS = 400


def _default_sigint():
    """In the child, before exec: SIGINT as a terminal delivers it.  A shell's background job
    inherits SIGINT ignored, and Python then installs no KeyboardInterrupt handler: a test run
    in the background would see the interrupt ignored and the sweep finish."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _records(store: Path) -> int:
    try:  # the output check creates the store and removes it again before the sweep begins
        data = store.read_bytes()
    except FileNotFoundError:
        return 0
    return max(sum(1 for line in data.split(b"\n") if line.strip()) - 1, 0)


def _start(args, store: Path):
    cmd = [sys.executable, "-m", "mbxval.comparisons.cli", *GRID, "--store", str(store), *args]
    # a later --resolution overrides the grid's
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)


def _wait_for_records(proc, store: Path, n: int, timeout: float = 120.0) -> int:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            pytest.fail(f"the sweep ended before {n} points were stored: {proc.stderr.read()}")
        got = _records(store)
        if got >= n:
            return got
        time.sleep(0.01)
    proc.kill()
    pytest.fail(f"fewer than {n} points stored after {timeout} s")


def _children(pid: int) -> list[int]:
    """The worker processes of ``pid`` (spawned: ``spawn_main`` on their command line; the
    resource tracker that ``spawn`` starts beside them is not a worker)."""
    kids = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        kids += [int(k) for k in text]
    return [k for k in kids if _is_worker(k)]


def _is_worker(pid: int) -> bool:
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")
    except OSError:
        return False
    return b"spawn_main" in cmd and b"resource_tracker" not in cmd


def _resume(store: Path, workers: str, extra=()) -> dict:
    done = subprocess.run([sys.executable, "-m", "mbxval.comparisons.cli", *GRID, "--store",
                           str(store), "--resume", "--json", "--workers", workers, *extra],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@pytest.mark.slow
def test_an_interrupted_serial_sweep_keeps_every_finished_point(tmp_path):
    store = tmp_path / "serial.jsonl"
    proc = _start(["--workers", "1", *SERIAL], store)
    _wait_for_records(proc, store, 4)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err
    kept = _records(store)
    assert 4 <= kept < SERIAL_CELLS
    res = _resume(store, "1", SERIAL)
    assert res["sweep"]["reused"] == kept
    assert res["sweep"]["ran"] + kept == SERIAL_CELLS


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs /proc to find the workers")
def test_a_killed_worker_loses_no_finished_point(tmp_path):
    store = tmp_path / "pool.jsonl"
    proc = _start(["--workers", "2"], store)
    _wait_for_records(proc, store, 3)
    workers = _children(proc.pid)
    assert workers, "the process pool has no worker processes"
    os.kill(workers[0], signal.SIGKILL)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 3, err
    assert "a worker process died" in err and "--resume" in err and "Traceback" not in err
    kept = _records(store)
    assert kept >= 3
    res = _resume(store, "2")
    assert res["sweep"]["reused"] == kept and res["sweep"]["ran"] + kept == CELLS


def test_a_dead_worker_is_a_named_error_whichever_call_sees_it_first(tmp_path):
    """The pool reports a dead worker either through the result of the task it ran or through the
    next submit, whichever the main thread reaches first: both must name the failure and keep the
    finished points (the killed-worker test above met the second path on a loaded CI machine)."""
    from mbxval.comparisons.runs import sweep

    for attempt in range(3):
        store = sweep.Store(tmp_path / f"die{attempt}.jsonl", study="test", config={})
        # operator.call(payload) runs payload(): every task is a picklable partial; one kills its
        # worker with os._exit (no exception, no cleanup: a SIGKILL as the pool sees it)
        items = [(f"p{i}", functools.partial(dict, i=i)) for i in range(6)]
        items += [("dies", functools.partial(os._exit, 9))]
        items += [(f"q{i}", functools.partial(dict, i=i)) for i in range(40)]
        with pytest.raises(sweep.SweepError, match="a worker process died.*rerun with --resume") as err:
            sweep.run_map(operator.call, items, workers=2, store=store)
        store.close()
        again = sweep.Store(store.path, study="test", config={}, resume=True)
        kept = dict(again.done)
        again.close()
        assert f"{len(kept)} finished points are safe" in str(err.value)
        assert "dies" not in kept and all(kept[k] == {"i": int(k[1:])} for k in kept)


def test_an_existing_store_is_never_emptied_silently(tmp_path):
    store = tmp_path / "s.jsonl"
    first = subprocess.run([sys.executable, "-m", "mbxval.comparisons.cli", "basins",
                            "paper-q07885-green", "--resolution", "2", "--exponent-periods", "0",
                            "--quiet", "--workers", "1", "--store", str(store)],
                           capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    n = _records(store)
    assert n == 4
    again = subprocess.run([sys.executable, "-m", "mbxval.comparisons.cli", "basins",
                            "paper-q07885-green", "--resolution", "2", "--exponent-periods", "0",
                            "--quiet", "--workers", "1", "--store", str(store)],
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 2 and "--resume" in again.stderr and "--overwrite" in again.stderr
    assert _records(store) == n
    over = subprocess.run([sys.executable, "-m", "mbxval.comparisons.cli", "basins",
                           "paper-q07885-green", "--resolution", "2", "--exponent-periods", "0",
                           "--quiet", "--workers", "1", "--store", str(store), "--overwrite"],
                          capture_output=True, text=True, timeout=300)
    assert over.returncode == 0 and _records(store.with_name("s.jsonl.old")) == n


def test_a_damaged_store_is_reported_with_file_and_line_before_any_work(tmp_path):
    from mbxval.comparisons.runs.sweep import Store, StoreError
    path = tmp_path / "d.jsonl"
    with Store(path, study="t", config={"a": 1}) as st:
        st.add("k1", {"v": 1})
        st.add("k2", {"v": 2})
    lines = path.read_text().splitlines()
    path.write_text("\n".join([lines[0], lines[1], "{not json", lines[2]]) + "\n")
    with pytest.raises(StoreError, match=r"d\.jsonl:3: not a JSON line"):
        Store(path, study="t", config={"a": 1}, resume=True)
    path.write_text("\n".join([lines[0], '{"key": "k1", "record": 5}']) + "\n")
    with pytest.raises(StoreError, match=r"d\.jsonl:2: not a \{key, record\} line"):
        Store(path, study="t", config={"a": 1}, resume=True)


def test_two_writers_of_one_store_are_refused(tmp_path):
    from mbxval.comparisons.runs.sweep import Store
    path = tmp_path / "l.jsonl"
    with Store(path, study="t", config={}):
        code = ("import sys; from mbxval.comparisons.runs.sweep import Store\n"
                f"Store({str(path)!r}, study='t', config={{}}, resume=True)")
        other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
        assert other.returncode != 0 and "in use by mbxval process" in other.stderr


def test_a_scenario_name_cannot_escape_the_store_folder(tmp_path):
    from mbxval.comparisons.runs.sweep import store_path
    p = store_path(str(tmp_path / "store" / "{scenario}.jsonl"), scenario="../../etc/x", config={})
    assert p.parent == tmp_path / "store" and ".." not in p.name and "/" not in p.name
