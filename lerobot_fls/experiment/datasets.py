"""The experiment's datasets: one exemplar and a Constrained and a Normal dataset per collection.

Made by the same code as ``fls demo`` (``run_exemplar`` then ``collect`` in both modes), under
``<outputs>/collections/<name>/``. ``dataset_hash`` fingerprints a dataset's content, so results
trained on different data are never mixed in one table.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from lerobot_fls.collect import MODES, collect, collection_started, run_exemplar
from lerobot_fls.constraints import ConstraintSet
from lerobot_fls.experiment.spec import Collection, ExperimentSpec

HASHED_FOLDERS = ("data", "videos")
"""What a dataset hash covers: the frames' table (states, actions, phases, ...) and the videos."""


def collection_dir(spec: ExperimentSpec, collection: Collection) -> Path:
    return spec.outputs_dir / "collections" / collection.name


def dataset_root(spec: ExperimentSpec, collection: Collection, mode: str) -> Path:
    return collection_dir(spec, collection) / mode


def repo_id(collection: Collection, mode: str) -> str:
    return f"local/fls_peg_transfer_{mode}_{collection.name}"


def dataset_hash(root: str | Path) -> str:
    """sha256 (hex) over the relative paths and bytes of every file under ``data/`` and ``videos/``."""
    root = Path(root)
    digest = hashlib.sha256()
    for folder in HASHED_FOLDERS:
        for path in sorted((root / folder).rglob("*")):
            if path.is_file():
                digest.update(path.relative_to(root).as_posix().encode())
                digest.update(path.read_bytes())
    return digest.hexdigest()


def ensure_collection(spec: ExperimentSpec, collection: Collection) -> dict[str, Path]:
    """Make the collection's exemplar and datasets if a previous run has not finished them; returns the
    dataset root per mode. A dataset without its completion mark is an interrupted collection, resumed
    from its journal."""
    folder = collection_dir(spec, collection)
    folder.mkdir(parents=True, exist_ok=True)
    constraints_path = folder / "constraints.json"
    if not constraints_path.is_file():
        run_exemplar(constraints_path, seed=collection.seed, source_peg=collection.exemplar_source_peg)
    constraints = ConstraintSet.load(constraints_path)
    roots = {}
    for mode in MODES:
        root = dataset_root(spec, collection, mode)
        done = root.with_name(root.name + ".complete")
        if not done.is_file():
            collect(
                mode,
                constraints,
                root,
                repo_id(collection, mode),
                episodes_per_peg=collection.episodes_per_peg,
                seed=collection.seed,
                depth_bias_std_m=collection.depth_bias_std_m,
                max_attempts=collection.max_attempts,
                resume=collection_started(root),
            )
            done.write_text(dataset_hash(root) + "\n")
        roots[mode] = root
    return roots
