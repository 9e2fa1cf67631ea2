"""The collection journal: every finished attempt of a collection, written atomically as it ends.

A collection's journal (``<root>.journal/`` beside the dataset root) is what a collection has done:
``journal.json`` (mode, constraints, protocol) and one record per finished attempt
(``attempts/000007.json``; kept attempts also ``attempts/000007.npz`` with their frames). A record is
written to a temporary file, synced and renamed into place, so a process killed at any moment leaves
every earlier attempt whole and no trace of the one in flight. The LeRobotDataset is built from the
journal, so ``--resume`` can always rebuild it, and the journal is removed once the collection is done.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

import numpy as np

from lerobot_fls.errors import JournalError

JOURNAL_FORMAT = "lerobot_fls.collection_journal"
JOURNAL_VERSION = 1
PARTIAL_SUFFIX = ".partial"


def journal_path(root: str | Path) -> Path:
    """Where the journal of the dataset at ``root`` lives: ``<root>.journal`` beside it."""
    root = Path(root)
    return root.with_name(root.name + ".journal")


def write_atomic(path: Path, write: Callable[[BinaryIO], object]) -> None:
    """Create ``path`` with ``write(file)`` so that it is whole or absent after a crash (temp, fsync, rename)."""
    partial = path.with_name(path.name + PARTIAL_SUFFIX)
    try:
        with open(partial, "wb") as file:
            write(file)
            file.flush()
            os.fsync(file.fileno())
        os.replace(partial, path)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    directory = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)


def _json_writer(document: dict) -> Callable[[BinaryIO], object]:
    return lambda file: file.write(json.dumps(document, indent=2).encode())


class CollectionJournal:
    """The finished attempts of one collection, in the folder ``path``."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.attempts_dir = self.path / "attempts"

    def exists(self) -> bool:
        return (self.path / "journal.json").is_file()

    def create(self, header: dict) -> None:
        """Start an empty journal described by ``header`` (JSON-serialisable); the header's file is the
        commit point (a folder without it, from a process killed here, is no journal and is reused)."""
        self.attempts_dir.mkdir(parents=True, exist_ok=True)
        document = {"format": JOURNAL_FORMAT, "version": JOURNAL_VERSION} | header
        write_atomic(self.path / "journal.json", _json_writer(document))

    def header(self) -> dict:
        """The header given to ``create`` (without the format fields)."""
        try:
            document = json.loads((self.path / "journal.json").read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise JournalError(f"{self.path} holds no readable collection journal ({exc})") from exc
        if document.pop("format", None) != JOURNAL_FORMAT or document.pop("version", None) != JOURNAL_VERSION:
            raise JournalError(f"{self.path} is not a {JOURNAL_FORMAT} v{JOURNAL_VERSION} folder")
        return document

    def records(self) -> list[dict]:
        """The finished attempts' records in attempt order; leftovers of an attempt in flight are removed."""
        for leftover in self.attempts_dir.glob(f"*{PARTIAL_SUFFIX}"):
            leftover.unlink()
        records = [json.loads(p.read_text()) for p in sorted(self.attempts_dir.glob("*.json"))]
        for expected, record in enumerate(records):
            if record["attempt"] != expected:
                raise JournalError(f"{self.attempts_dir} misses the record of attempt {expected}")
        return records

    def append(self, record: dict, frames: dict[str, np.ndarray] | None) -> None:
        """Record a finished attempt (``record["attempt"]`` numbers it); ``frames``: the columns of a kept one."""
        stem = self.attempts_dir / f"{record['attempt']:06d}"
        if frames is not None:  # allow_pickle: numpy's default, named so that no column is taken for it
            write_atomic(stem.with_suffix(".npz"), lambda file: np.savez(file, allow_pickle=True, **frames))
        write_atomic(stem.with_suffix(".json"), _json_writer(record))  # the commit point

    def frames(self, attempt: int) -> dict[str, np.ndarray]:
        """The frame columns of a kept attempt, as given to ``append``."""
        with np.load(self.attempts_dir / f"{attempt:06d}.npz") as archive:
            return {key: archive[key] for key in archive.files}

    @contextmanager
    def lock(self) -> Iterator[None]:
        """Hold the journal for this process; another collection on the same root is refused."""
        with open(self.path / "lock", "w") as file:
            try:
                fcntl.flock(file, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError as exc:
                raise JournalError(
                    f"another fls collect is writing {self.path.parent}; wait for it to end"
                ) from exc
            yield

    def remove(self) -> None:
        """Delete the journal; its header goes first, so a removal killed halfway leaves no journal."""
        (self.path / "journal.json").unlink(missing_ok=True)
        shutil.rmtree(self.path)
