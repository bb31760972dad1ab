"""The label file of a teacher: sqlite in the run folder, WAL mode, one autocommitted row per
label, so a kill loses nothing written and a resumed run (or a second one) finds every label.
Both the LLM's cache and the bot oracle keep their labels in one."""

from __future__ import annotations

import os
import sqlite3
import sys
import threading
import time


class ForeignLabels(ValueError):
    """The label file holds another model's or prompt's labels (reported as one line)."""


class LabelStore:
    """The sqlite file of labels. One connection behind a lock (sqlite objects are per thread
    unless shared explicitly); every write is its own committed transaction."""

    def __init__(self, path: str, identity: str):
        self.path = path
        self._lock = threading.Lock()
        try:
            self._db = self._open(path)
        except sqlite3.DatabaseError as err:
            # A damaged cache costs only labels: keep it for inspection, start a new one.
            aside = f"{path}.damaged-{time.strftime('%Y%m%d-%H%M%S')}"
            for suffix in ("", "-wal", "-shm"):
                if os.path.exists(path + suffix):
                    os.replace(path + suffix, aside + suffix)
            print(f"warning: {path} is damaged ({err}); moved to {aside}, starting a new label cache",
                  file=sys.stderr)
            self._db = self._open(path)
        self._db.execute("INSERT OR IGNORE INTO meta VALUES ('identity', ?)", (identity,))
        (stored,), = self._db.execute("SELECT value FROM meta WHERE name = 'identity'").fetchall()
        if stored != identity:
            # Labels of another model or prompt would silently teach the wrong thing.
            self._db.close()
            raise ForeignLabels(f"{path} holds labels of another teacher ({stored}), not {identity}; "
                                "use another run dir or label file")

    @staticmethod
    def _open(path: str):
        db = sqlite3.connect(path, isolation_level=None, check_same_thread=False, timeout=30)
        try:
            db.execute("PRAGMA journal_mode=WAL")
            db.execute("PRAGMA synchronous=NORMAL")  # WAL + NORMAL: a process kill loses nothing committed
            db.execute("CREATE TABLE IF NOT EXISTS meta (name TEXT PRIMARY KEY, value TEXT)")
            db.execute("CREATE TABLE IF NOT EXISTS labels (key INTEGER PRIMARY KEY, choice INTEGER NOT NULL, "
                       "answer TEXT, state TEXT, mission TEXT, seconds REAL, created REAL)")
            db.execute("SELECT count(*) FROM labels").fetchall()  # reads the file: damage shows here
            db.execute("SELECT value FROM meta WHERE name = 'identity'").fetchall()
        except sqlite3.DatabaseError:
            db.close()
            raise
        return db

    def load(self) -> dict[int, int]:
        with self._lock:
            return dict(self._db.execute("SELECT key, choice FROM labels").fetchall())

    def put(self, key: int, choice: int, answer: str, state: str, mission: str, seconds: float) -> None:
        with self._lock:
            self._db.execute("INSERT OR REPLACE INTO labels VALUES (?, ?, ?, ?, ?, ?, ?)",
                             (key, choice, answer, state, mission, seconds, time.time()))

    def close(self) -> None:
        with self._lock:
            self._db.close()
