"""Where a study lives: opening its Optuna storage, sharing it between workers, setting it aside.

:func:`open_storage` turns a study's storage (a path: SQLite; an RDB URL; ``journal:PATH``; an
Optuna storage; ``None``: in memory) into an Optuna storage or a :class:`StorageError` naming it,
before anything is written. Dead local workers' RUNNING trials are failed (:func:`fail_dead_local`);
a study whose stored settings differ is set aside (:func:`set_aside`). The rules are in
:mod:`qdlib.tuning.engine`.
"""

from __future__ import annotations

import logging
import os
import re
import socket
import time
import warnings
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import FrozenTrial, TrialState

from qdlib import io

_log = logging.getLogger(__name__)

__all__ = [
    "StorageError",
    "check_storage",
    "connect_storage",
    "open_storage",
]


class StorageError(ValueError):
    """A study storage that cannot be opened: ``url`` (password hidden) and ``reason``."""

    def __init__(self, url: str, reason: str) -> None:
        super().__init__(f"cannot open the study storage {url}: {reason}")
        self.url, self.reason = url, reason


HEARTBEAT_S = 60.0
"""Heartbeat interval of trials in a shared server storage (s); a trial silent for three
intervals is taken for a killed worker's."""


JOURNAL_PREFIX = "journal:"
"""``bo.storage`` prefix of Optuna's journal file storage (``journal:PATH``)."""


def open_storage(
    storage: str | os.PathLike | optuna.storages.BaseStorage | None,
    *,
    heartbeat_s: float | None = HEARTBEAT_S,
) -> optuna.storages.BaseStorage:
    """The Optuna storage ``storage`` names, opened (tables created if new).

    A path becomes ``sqlite:///<absolute path>`` (parent folders created), ``journal:PATH``
    Optuna's journal file storage at ``PATH`` (parent folders created), a string with ``://``
    an RDB URL, an Optuna storage is returned as it is and ``None`` is a new in-memory
    storage. RDB URLs other than SQLite (a server that several workers share) record trial
    heartbeats every ``heartbeat_s`` seconds (``None``: none), with a grace period of three
    intervals (module docstring).

    Raises
    ------
    StorageError
        If the URL cannot be opened: unknown dialect, missing driver, no server, no access.
    """
    if storage is None:
        return optuna.storages.InMemoryStorage()
    if isinstance(storage, optuna.storages.BaseStorage):
        return storage
    if isinstance(storage, str) and storage.startswith(JOURNAL_PREFIX):
        path = Path(storage[len(JOURNAL_PREFIX):]).absolute()
        path.parent.mkdir(parents=True, exist_ok=True)
        backend = optuna.storages.journal.JournalFileBackend(str(path))
        return optuna.storages.JournalStorage(backend)
    if isinstance(storage, str) and "://" in storage:
        url = storage
    else:
        path = Path(storage).absolute()
        path.parent.mkdir(parents=True, exist_ok=True)
        url = f"sqlite:///{path}"
    beat: dict[str, Any] = {}
    if heartbeat_s is not None and not url.startswith("sqlite"):
        if not (heartbeat_s >= 1 and float(heartbeat_s).is_integer()):
            raise ValueError(f"heartbeat_s must be a whole number of seconds >= 1 or None, "
                             f"got {heartbeat_s!r}")
        interval = int(heartbeat_s)
        beat = {"heartbeat_interval": interval, "grace_period": 3 * interval,
                "heartbeat_stale_trial_callback": _log_stale}
    for attempt in range(1, _CREATE_ATTEMPTS + 1):
        try:
            with warnings.catch_warnings():  # the heartbeat is "experimental" in Optuna 5.1
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return optuna.storages.RDBStorage(url, **beat)
        except Exception as err:  # SQLAlchemy and driver errors have no common base class
            if attempt < _CREATE_ATTEMPTS and _creation_race(err):
                # Another worker is creating the same tables (optuna/optuna#1092): once it
                # has, opening them succeeds.
                _log.info("storage %s: tables being created by another worker; retrying",
                          _hide_password(url))
                time.sleep(0.5 * attempt)
                continue
            reason = _first_line(err)
            if isinstance(err, ImportError) and err.__cause__ is not None:  # "install it"
                reason = f"its driver is not installed ({_first_line(err.__cause__)})"
            raise StorageError(_hide_password(url), reason) from err
    raise AssertionError("unreachable: the last attempt returns or raises")


def check_storage(storage: str) -> tuple[str, str] | None:
    """What is wrong with ``bo.storage`` = ``storage``, as ``(problem, fix)``, or ``None``;
    nothing is opened or written.

    A storage is ``journal:PATH`` or an RDB URL whose dialect and driver are installed;
    a file storage's folder (the journal's, SQLite's) must exist and be writable. A bare path
    is refused: :func:`open_storage` would take it for a SQLite file in the working folder.
    """
    rdb_fix = ("give a server URL (postgresql+psycopg://user@host:port/db), "
               "journal:PATH, or null (one SQLite file a study)")
    if storage.startswith(JOURNAL_PREFIX):
        return _folder_problem(Path(storage[len(JOURNAL_PREFIX):]), "journal")
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError, NoSuchModuleError

    try:
        url = make_url(storage)
    except ArgumentError:
        return f"{_hide_password(storage)!r} is neither a URL nor journal:PATH", rdb_fix
    try:
        url.get_dialect().import_dbapi()
    except NoSuchModuleError:
        return f"SQLAlchemy has no database dialect {url.drivername!r}", rdb_fix
    except ImportError as err:
        return (f"the driver of {url.drivername} is not installed ({_first_line(err)})",
                "use postgresql+psycopg:// with the postgres extra (pip install -e "
                "'.[postgres]'), or install that driver")
    if url.get_backend_name() == "sqlite":
        if url.database in (None, "", ":memory:"):
            return "an in-memory SQLite storage is not shared between jobs", rdb_fix
        return _folder_problem(Path(url.database), "SQLite")
    return None


def _folder_problem(path: Path, what: str) -> tuple[str, str] | None:
    if not str(path) or path.is_dir():
        return (f"the {what} file {str(path) or '(none)'!r} is a folder",
                "name a file (journal:PATH/study.log, sqlite:///PATH/studies.db)")
    if what == "SQLite" and path.is_file() and path.stat().st_size:
        with path.open("rb") as fh:
            if fh.read(16) != b"SQLite format 3\x00":
                return (f"{path} is not an SQLite database",
                        "name a new file or an SQLite database")
    folder = path.absolute().parent
    if not folder.is_dir():
        return (f"the {what} file's folder {folder} does not exist",
                f"create it first (mkdir -p {folder}) or name a file in an existing folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"the {what} file's folder {folder} is not writable", "name a writable folder"
    return None


def connect_storage(storage: str, *, timeout_s: float = 10.0) -> str | None:
    """Why the server of an RDB URL ``storage`` cannot be reached (connect, then disconnect:
    no table is made), or ``None``; file storages (journal, SQLite) are not opened."""
    if storage.startswith(JOURNAL_PREFIX):
        return None
    import sqlalchemy
    from sqlalchemy.engine import make_url

    url = make_url(storage)
    if url.get_backend_name() == "sqlite":
        return None
    args = {"connect_timeout": int(timeout_s)} if url.get_backend_name() != "mssql" else {}
    engine = sqlalchemy.create_engine(url, connect_args=args)
    try:
        with engine.connect():
            return None
    except Exception as err:  # SQLAlchemy and driver errors have no common base class
        return f"cannot connect to {_hide_password(storage)}: {_first_line(err)}"
    finally:
        engine.dispose()


_CREATE_ATTEMPTS = 5
"""Tries to open an RDB storage whose tables another worker creates at the same moment."""


def _creation_race(err: Exception) -> bool:
    """Whether ``err`` is two workers creating Optuna's tables at once: PostgreSQL's unique
    type name, or a table or row that appeared since this worker looked."""
    text = str(err)
    return any(
        marker in text
        for marker in ("pg_type_typname_nsp_index", "already exists", "duplicate key value")
    )


def _log_stale(study: optuna.Study, trial: FrozenTrial) -> None:
    _log.warning(
        "study %r: trial %d of worker %s stopped beating (killed?); marked FAIL",
        study.study_name, trial.number, trial.user_attrs.get("worker", "?"),
    )


def shared(storage: optuna.storages.BaseStorage) -> bool:
    """Whether ``storage`` is one that several workers share (module docstring)."""
    if isinstance(storage, optuna.storages.JournalStorage):
        return True
    return (isinstance(storage, optuna.storages.RDBStorage)
            and storage.get_heartbeat_interval() is not None)


def worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def local_check_age_s(storage: optuna.storages.BaseStorage) -> float:
    """Age of a RUNNING trial before :func:`fail_dead_local` may fail it: none for the
    journal (no heartbeat), twice the grace period with a heartbeat, which goes first."""
    if isinstance(storage, optuna.storages.RDBStorage):
        interval = storage.get_heartbeat_interval()
        if interval is not None:
            return 6.0 * interval
    return 0.0


def fail_dead_local(study: optuna.Study, min_age_s: float) -> None:
    """Mark FAIL the RUNNING trials (started at least ``min_age_s`` ago) of workers on this
    host whose process is gone: what a heartbeat would find, for the journal storage (which
    has none) and for a worker killed before its trial's first beat."""
    host = socket.gethostname()
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        where, _, pid = str(t.user_attrs.get("worker", "")).rpartition(":")
        if where != host or not pid.isdigit() or _alive(int(pid)):
            continue
        start = t.datetime_start
        if start is not None:  # naive local time (RDB) or aware UTC (journal)
            age = datetime.now(start.tzinfo) - start
            if age.total_seconds() < min_age_s:
                continue
        _log.warning("study %r: trial %d of worker %s, which is gone; marking it FAIL",
                     study.study_name, t.number, t.user_attrs["worker"])
        try:
            study.tell(t.number, state=TrialState.FAIL)
        except (ValueError, RuntimeError):  # another worker was first
            pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    return True


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


def _hide_password(url: str) -> str:
    """``url`` with its password, if any, shown as ``***``: in the user part (``u:pw@``,
    also where the URL does not parse or the password holds an ``@``) and as a query
    parameter (``?password=pw``)."""
    text = re.sub(r"([A-Za-z0-9+._%-]*:)[^/]*@", r"\1***@", url)
    return re.sub(r"([?&](?:password|passwd|pwd)=)[^&]*", r"\1***", text, flags=re.IGNORECASE)


def _sqlite_file(storage: str | os.PathLike | optuna.storages.BaseStorage | None) -> Path | None:
    """The SQLite file a path or ``sqlite:///`` URL names (None for anything else)."""
    if storage is None or isinstance(storage, optuna.storages.BaseStorage):
        return None
    if isinstance(storage, str) and storage.startswith(JOURNAL_PREFIX):
        return None
    if not (isinstance(storage, str) and "://" in storage):
        return Path(storage).absolute()
    from sqlalchemy.engine import make_url

    url = make_url(storage)
    if url.get_backend_name() != "sqlite" or url.database in (None, "", ":memory:"):
        return None
    return Path(url.database).absolute()


def where_and_fix(
    storage: str | os.PathLike | optuna.storages.BaseStorage | None, study_name: str
) -> tuple[str, str]:
    """Where the study is, and how to start it afresh, for an error message."""
    path = _sqlite_file(storage)
    if path is not None:
        return str(path), f"delete {path} (the study's SQLite file) or use another study name"
    if isinstance(storage, str):
        url = _hide_password(storage)
        return url, (
            f"run `optuna delete-study --storage '{url}' --study-name '{study_name}'` "
            "or use another study name"
        )
    return "the given storage", "delete the study from the storage or use another study name"


def set_aside(
    opened: optuna.storages.BaseStorage,
    storage: str | os.PathLike | optuna.storages.BaseStorage | None,
    study_name: str,
    diff: Mapping[str, tuple[Any, Any]],
    keep: Sequence[str],
) -> optuna.storages.BaseStorage:
    """Keep a mismatched study aside (module docstring); returns the storage to start afresh in."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    reason = io.describe_differences(diff)
    path = _sqlite_file(storage)
    if path is not None and isinstance(opened, optuna.storages.RDBStorage):
        stale = path.with_name(f"{path.name}.stale-{stamp}")
        n = 1
        while stale.exists():
            stale, n = path.with_name(f"{path.name}.stale-{stamp}-{n}"), n + 1
        opened.remove_session()
        opened.engine.dispose()
        for suffix in ("", "-journal", "-wal", "-shm"):  # SQLite's side files, if any
            if Path(f"{path}{suffix}").exists():
                os.replace(f"{path}{suffix}", f"{stale}{suffix}")
        fresh = open_storage(storage)
        kept = []
        if keep:
            old = optuna.storages.RDBStorage(f"sqlite:///{stale}")
            kept = [s.study_name for s in old.get_all_studies() if s.study_name in set(keep)]
            for name in kept:
                optuna.copy_study(from_study_name=name, from_storage=old, to_storage=fresh)
            old.engine.dispose()
        _log.warning(
            "study %r was made with other settings or inputs (%s): %s set aside as %s%s; "
            "starting the study afresh",
            study_name, reason, path, stale.name,
            f", studies {kept} copied back" if kept else "",
        )
        return fresh
    names = {s.study_name for s in opened.get_all_studies()}
    aside, n = f"{study_name}.stale-{stamp}", 1
    while aside in names:
        aside, n = f"{study_name}.stale-{stamp}-{n}", n + 1
    optuna.copy_study(
        from_study_name=study_name, from_storage=opened, to_storage=opened, to_study_name=aside
    )
    optuna.delete_study(study_name=study_name, storage=opened)
    _log.warning(
        "study %r was made with other settings or inputs (%s): kept aside as study %r; "
        "starting the study afresh",
        study_name, reason, aside,
    )
    return opened
