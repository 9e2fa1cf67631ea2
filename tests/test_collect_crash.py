"""Crash-safe collection: killed or out of disk at any moment, a resume gives the uninterrupted dataset."""

import errno
import json
import subprocess
import sys
import time

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_fls import journal as journal_module
from lerobot_fls.collect import SIDECAR, collect
from lerobot_fls.experiment.datasets import dataset_hash
from lerobot_fls.journal import CollectionJournal, JournalError, journal_path
from lerobot_fls.recording import VIDEO_BACKEND, DemonstrationWriter

pytestmark = pytest.mark.slow

PROTOCOL = {"mode": "normal", "episodes_per_peg": 1, "seed": 2}


def _fingerprint(root):
    """What must equal the uninterrupted run's: the frames and videos, and the collection sidecar."""
    dataset = LeRobotDataset("local/x", root=root, video_backend=VIDEO_BACKEND)
    dataset[dataset.num_frames - 1]  # loadable to its last frame
    return dataset_hash(root), json.loads((root / SIDECAR).read_text())


def _collect(constraints, root, resume=False):
    return collect(
        PROTOCOL["mode"],
        constraints,
        root,
        "local/x",
        episodes_per_peg=PROTOCOL["episodes_per_peg"],
        seed=PROTOCOL["seed"],
        resume=resume,
        progress=False,
    )


@pytest.fixture(scope="module")
def reference(exemplar, tmp_path_factory):
    """The uninterrupted collection and the wall time (s) of the CLI's run from the moment its journal
    exists (before it, nothing is written: the process is starting)."""
    path, _, _ = exemplar
    root = tmp_path_factory.mktemp("reference") / "dataset"
    process = subprocess.Popen(_cli(path, root), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    journal_made = _wait_for_journal(process, root)
    assert process.wait(timeout=600) == 0
    return _fingerprint(root), time.perf_counter() - journal_made


def _cli(constraints_path, root, resume=False):
    return [
        sys.executable,
        "-m",
        "lerobot_fls.cli",
        "collect",
        "--mode",
        PROTOCOL["mode"],
        "--constraints",
        str(constraints_path),
        "--root",
        str(root),
        "--repo-id",
        "local/x",
        "--episodes-per-peg",
        str(PROTOCOL["episodes_per_peg"]),
        "--seed",
        str(PROTOCOL["seed"]),
    ] + (["--resume"] if resume else [])


def _wait_for_journal(process: subprocess.Popen, root) -> float:
    """Wait until the journal of ``root`` has its header (or ``process`` has ended); returns that moment
    (``time.perf_counter``)."""
    journal = CollectionJournal(journal_path(root))
    while not journal.exists() and process.poll() is None:
        time.sleep(0.02)
    return time.perf_counter()


def _kill_after(command, root, seconds):
    """Run ``command`` and SIGKILL it ``seconds`` after the journal of ``root`` has its header; returns its
    exit status."""
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_for_journal(process, root)
        return process.wait(timeout=seconds)
    except subprocess.TimeoutExpired:
        process.kill()
        return process.wait()


def test_sigkill_at_random_moments_then_resume_gives_the_uninterrupted_dataset(exemplar, reference, tmp_path):
    path, _, _ = exemplar
    expected, seconds = reference
    rng = np.random.default_rng(0)
    # Random moments over the whole run, one late enough to fall into the build of the dataset at the end,
    # and in one round the first resume is killed too.
    moments = [*rng.uniform(0.25, 0.9, size=2), 0.97]
    for round_, fraction in enumerate(moments):
        root = tmp_path / f"round{round_}" / "dataset"
        root.parent.mkdir()
        _kill_after(_cli(path, root), root, fraction * seconds)
        if round_ == 0:
            _kill_after(_cli(path, root, resume=True), root, rng.uniform(0.3, 0.8) * seconds)
        result = subprocess.run(_cli(path, root, resume=True), capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, (fraction, result.stderr[-2000:])
        assert _fingerprint(root) == expected, f"killed at {fraction:.2f} of the run"
        assert not journal_path(root).exists()
        assert sorted(p.name for p in root.parent.iterdir()) == ["dataset"]  # no staging copy left


def _failing_after(calls_before_failure, function):
    """``function`` that raises ENOSPC once it was called ``calls_before_failure`` times."""
    calls = {"n": 0}

    def wrapped(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] > calls_before_failure:
            raise OSError(errno.ENOSPC, "No space left on device")
        return function(*args, **kwargs)

    return wrapped


def _half_write_then_fail(path, write):
    """A ``write_atomic`` that runs out of space halfway through its temporary file."""
    partial = path.with_name(path.name + journal_module.PARTIAL_SUFFIX)
    with open(partial, "wb") as file:
        write(file)
    partial.write_bytes(partial.read_bytes()[: partial.stat().st_size // 2])
    raise OSError(errno.ENOSPC, "No space left on device")


@pytest.mark.parametrize("failure", ["journal_write_1", "journal_write_4", "dataset_build"])
def test_disk_full_at_a_write_loses_no_finished_demonstration(
    exemplar, reference, tmp_path, monkeypatch, failure
):
    _, constraints, _ = exemplar
    expected, _ = reference
    root = tmp_path / "dataset"
    if failure.startswith("journal_write"):  # the header is write 0; then a record (and frames) per attempt
        healthy = journal_module.write_atomic
        allowed = int(failure.rsplit("_", 1)[1])
        calls = {"n": 0}

        def flaky(path, write):
            calls["n"] += 1
            return healthy(path, write) if calls["n"] <= allowed else _half_write_then_fail(path, write)

        monkeypatch.setattr(journal_module, "write_atomic", flaky)
    else:  # the journal is whole; the disk fills while the LeRobotDataset is encoded
        monkeypatch.setattr(
            DemonstrationWriter, "add_episode", _failing_after(1, DemonstrationWriter.add_episode)
        )
    with pytest.raises(OSError, match="No space left"):
        _collect(constraints, root)
    monkeypatch.undo()
    journal = CollectionJournal(journal_path(root))
    with journal.lock(), pytest.raises(JournalError, match="another fls collect"):
        _collect(constraints, root, resume=True)  # a second writer is refused while one holds the root
    _collect(constraints, root, resume=True)
    assert _fingerprint(root) == expected


def test_a_kill_while_the_journal_is_made_or_removed_is_recovered(exemplar, reference, tmp_path):
    _, constraints, _ = exemplar
    expected, _ = reference
    root = tmp_path / "dataset"
    (journal_path(root) / "attempts").mkdir(parents=True)  # killed after the folder, before its header
    _collect(constraints, root, resume=True)
    assert _fingerprint(root) == expected
    (journal_path(root) / "attempts").mkdir(parents=True)  # killed halfway through the removal at the end
    report = _collect(constraints, root, resume=True)
    assert report.already_complete and not journal_path(root).exists()
    assert _fingerprint(root) == expected
