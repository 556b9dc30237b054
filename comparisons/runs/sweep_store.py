"""The resumable results store of a sweep: one JSON line per finished task, locked, validated.

Line 1 is a header ``{"store": "mbxval-sweep", "study", "config_hash", "config"}``; every
further line is ``{"key": ..., "record": {...}}``, written when the task finishes (flushed and
fsync'ed), so an interrupted sweep loses no finished point.

Opening, by what is on disk:

* no file (or an empty one): a new store;
* an existing store and ``resume``: its lines are checked one by one before any work -- a
  line that is not a record, a record that does not match its study's schema (``validate``:
  a field missing, a number given as a string, ...) or a key repeated with another record
  is a :class:`StoreError` naming file and line, and so are settings other than this run's;
  a last line cut short by a crash mid-write is dropped with a :class:`StoreWarning` (that
  task runs again);
* an existing store and ``overwrite``: it is moved aside to ``PATH.old`` (``PATH.old.2``,
  ``.3``, ... when an earlier backup is there: no backup is ever replaced, so a second
  ``--overwrite`` cannot lose a complete store to a partial one) and a new one started;
* an existing store and neither: a :class:`StoreError` (finished work is never emptied
  silently).

While open, the store holds an exclusive lock (``PATH.lock``, recording its owner: see
:mod:`.locks`) and a flock on the store file itself, so a second process writing to the same
store is refused even when the lock file was deleted.  A store file that disappears (or is
replaced) while the sweep runs stops the sweep with :class:`StoreLost`, after writing the
records it held back to the path (or, if another file took its place, to ``PATH.recovered``).
"""
from __future__ import annotations

import hashlib
import json
import os
import warnings
from collections.abc import Callable
from pathlib import Path

from .locks import LockError, acquire_lock, flock_file, release_lock
from .results_folder import jsonable

__all__ = ["Store", "StoreError", "StoreWarning", "StoreLost", "config_hash", "store_path", "backup_path"]


class StoreError(ValueError):
    """A results store cannot be used (other settings, malformed); the message says why."""


class StoreWarning(UserWarning):
    """Something about a store the user should know but that stops nothing (a cut-short line)."""


class StoreLost(RuntimeError):
    """The store file vanished (or was replaced) while the sweep ran; the message says where its
    records were written back."""


def config_hash(config: dict) -> str:
    """A short stable hash of a JSON-able settings dict (what a store is valid for)."""
    text = json.dumps(jsonable(config), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def backup_path(path: Path) -> Path:
    """Where ``--overwrite`` moves an existing store: ``PATH.old``, or the first free
    ``PATH.old.N`` (N = 2, 3, ...): an earlier backup is never replaced."""
    path = Path(path)
    first = path.with_name(path.name + ".old")
    if not first.exists():
        return first
    n = 2
    while path.with_name(f"{path.name}.old.{n}").exists():
        n += 1
    return path.with_name(f"{path.name}.old.{n}")


class Store:
    """An append-only JSON-lines results store, one line per finished task (see the module
    docstring).  ``validate(record)`` (optional) returns an error text for a record that cannot
    be used, checked at opening."""

    def __init__(self, path, *, study: str, config: dict, resume: bool = False,
                 overwrite: bool = False, validate: Callable[[dict], str | None] | None = None):
        self.path = Path(path)
        self.study = study
        self.config = jsonable(config)
        self.hash = config_hash(config)
        self.done: dict[str, dict] = {}
        self.backup: Path | None = None
        self._validate = validate
        self._fh = None
        if resume and overwrite:
            raise StoreError(f"store {self.path}: resume and overwrite: reuse the store or start it "
                             "afresh, not both")
        if self.path.is_dir():
            raise StoreError(f"store {self.path}: is a folder; a file name is needed")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock_path = self.path.with_name(self.path.name + ".lock")
        self._lock = acquire_lock(self.path, f"store {self.path}", "--store")
        try:
            existing = self.path.exists() and self.path.stat().st_size > 0
            if existing and not (resume or overwrite):
                raise StoreError(
                    f"store {self.path}: exists and holds {self._count_lines()} finished points; "
                    "pass --resume to reuse them, --overwrite to start afresh (the old store is "
                    "kept as .old), or another --store")
            self._fh = self._open_locked()
            if existing and resume:
                self._load()
            else:
                if existing:  # overwrite: held by us now, moved aside whole
                    self.backup = backup_path(self.path)
                    os.replace(self.path, self.backup)
                    self._fh.close()
                    self._fh = self._open_locked()
                self._fh.seek(0)
                self._fh.truncate()
                self._write({"store": "mbxval-sweep", "study": study, "config_hash": self.hash,
                             "config": self.config})
            st = os.fstat(self._fh.fileno())
            self._ident = (st.st_ino, st.st_dev)
        except BaseException:
            if self._fh is not None:
                self._fh.close()
            release_lock(self._lock)
            raise

    def _open_locked(self):
        """The store file opened for appending, flocked (a second writer is refused even when
        the lock file beside it was removed)."""
        fh = open(self.path, "a+", encoding="utf-8")
        try:
            flock_file(fh, f"store {self.path}", "--store")
        except LockError:  # we hold PATH.lock, so another writer's lock file was removed
            fh.close()
            raise LockError(f"store {self.path}: in use by another process (it holds the store file, "
                            f"though its lock file {self._lock_path.name} was removed); wait for it or "
                            "use another --store") from None
        except BaseException:
            fh.close()
            raise
        return fh

    def _count_lines(self) -> int:
        with open(self.path, "rb") as fh:
            return max(sum(1 for line in fh if line.strip()) - 1, 0)

    def _load(self):
        with open(self.path, "rb") as fh:
            data = fh.read()
        lines = data.split(b"\n")
        where = f"store {self.path}"
        try:
            header = json.loads(lines[0])
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise StoreError(f"{where}:1: not a store header (is this an mbxval store?)") from None
        if not isinstance(header, dict) or header.get("store") != "mbxval-sweep":
            raise StoreError(f"{where}:1: not an mbxval results store")
        if header.get("study") != self.study or header.get("config_hash") != self.hash:
            raise StoreError(
                f"{where}: holds a {header.get('study')} sweep with settings "
                f"{header.get('config_hash')}, this run is a {self.study} sweep with settings "
                f"{self.hash}; use the same settings, --overwrite, or another --store")
        good = len(lines[0]) + 1  # bytes of complete, valid lines
        first_line: dict[str, int] = {}
        for n, line in enumerate(lines[1:], start=2):
            if not line.strip():
                good += len(line) + 1
                continue
            try:
                row = json.loads(line)
            except (json.JSONDecodeError, UnicodeDecodeError):
                if all(not rest.strip() for rest in lines[n:]) and not data.endswith(b"\n"):
                    warnings.warn(f"{where}:{n}: the last line was cut short (an interrupted "
                                  "write); that point runs again", StoreWarning, stacklevel=3)
                    break
                raise StoreError(f"{where}:{n}: not a JSON line (damaged store; fix or remove "
                                 "that line, or --overwrite)") from None
            if not (isinstance(row, dict) and isinstance(row.get("key"), str)
                    and isinstance(row.get("record"), dict)):
                raise StoreError(f"{where}:{n}: not a {{key, record}} line (damaged store)")
            key, record = row["key"], row["record"]
            problem = self._validate(record) if self._validate else None
            if problem:
                raise StoreError(f"{where}:{n}: record {key[:80]!r} {problem} (damaged store; fix "
                                 "or remove that line, or --overwrite)")
            if key in self.done and self.done[key] != record:
                raise StoreError(f"{where}:{n}: key {key[:80]!r} again, with another record than on "
                                 f"line {first_line[key]} (damaged store: two writers?); remove one "
                                 "of the lines, or --overwrite")
            first_line.setdefault(key, n)
            self.done[key] = record
            good += len(line) + 1
        if good < len(data) or not data.endswith(b"\n"):
            with open(self.path, "rb+") as fh:  # drop the partial line before appending
                fh.truncate(min(good, len(data)))
                if not data[:good].endswith(b"\n"):
                    fh.seek(0, os.SEEK_END)
                    fh.write(b"\n")

    def _write(self, obj):
        self._fh.write(json.dumps(jsonable(obj), separators=(",", ":")) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def _check_present(self):
        """The path still names the file this store writes to; else :class:`StoreLost`."""
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            st = None
        if st is not None and (st.st_ino, st.st_dev) == self._ident:
            return
        target = self.path if st is None else self.path.with_name(self.path.name + ".recovered")
        how = "was deleted" if st is None else "was replaced by another file"
        try:
            with open(target, "w", encoding="utf-8") as fh:
                for obj in ({"store": "mbxval-sweep", "study": self.study, "config_hash": self.hash,
                             "config": self.config},
                            *({"key": k, "record": r} for k, r in self.done.items())):
                    fh.write(json.dumps(jsonable(obj), separators=(",", ":")) + "\n")
            saved = f"its {len(self.done)} finished points were written back to {target}"
        except OSError as exc:
            saved = f"its {len(self.done)} finished points could not be written back ({exc.strerror})"
        raise StoreLost(f"store {self.path} {how} while the sweep ran; the sweep stopped and {saved}; "
                        "rerun with --resume")

    def add(self, key: str, record: dict):
        self.done[key] = record
        self._check_present()
        self._write({"key": key, "record": record})

    def close(self):
        if self._fh is not None and not self._fh.closed:
            self._fh.close()
        release_lock(self._lock)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def store_path(template: str | None, *, scenario: str, config: dict) -> Path | None:
    """The store path from a ``--store`` template ({scenario}, {hash}); None if empty."""
    if not template:
        return None
    # a name is never a path: only letters, digits, '-' and '_' (no separators, no dots)
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in str(scenario)) or "scenario"
    return Path(template.replace("{scenario}", safe).replace("{hash}", config_hash(config)))
