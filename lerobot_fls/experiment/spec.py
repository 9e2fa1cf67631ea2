"""The experiment spec: a TOML file naming the datasets, the policies, the cells and the evaluation.

A cell is one (policy, dataset, training seed): trained by ``lerobot-train``, evaluated by
``lerobot-eval``, written to ``<spec folder>/cells/<cell name>.json``. ``[[cells]]`` entries expand to
every combination of their ``datasets`` and ``seeds``. See ``results/paper/experiment.toml``.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lerobot_fls.collect import COLLECTION_MAX_ATTEMPTS, MODES
from lerobot_fls.errors import SpecError
from lerobot_fls.shield import SHIELD_MODES

DEFAULT_COLLECTION = "default"


@dataclass(frozen=True)
class Collection:
    """How one pair of Constrained and Normal datasets is made: ``fls demo``'s exemplar and protocol."""

    name: str
    seed: int = 0
    episodes_per_peg: int = 4
    exemplar_source_peg: int = 0
    depth_bias_std_m: float = 0.002
    max_attempts: int = COLLECTION_MAX_ATTEMPTS
    """Attempts per demonstration slot."""


@dataclass(frozen=True)
class PolicySetup:
    """One policy as a ``lerobot-train`` run: its type, fixed update count and extra arguments."""

    name: str
    type: str
    steps: int
    batch_size: int
    save_freq: int
    num_workers: int = 2
    args: tuple[str, ...] = ()
    seconds_per_update: float | None = None
    """Measured on the reference machine when the budget was fixed (informative)."""
    why: str = ""


@dataclass(frozen=True)
class Evaluation:
    """``fls evaluate`` settings: episodes per source peg from ``first_seed`` on, on a fixed thread count."""

    first_seed: int
    episodes_per_peg: int = 10
    batch_size: int = 10
    torch_threads: int = 1
    latency_steps: int = 100
    episode_length: int | None = None
    """Env steps per episode; None: the env's default (400)."""


@dataclass(frozen=True)
class DepthSweep:
    """Depth errors (std of the surgeon's z bias, m) x dataset seeds, ``episodes_per_peg`` per source peg."""

    depth_bias_std_m: tuple[float, ...]
    seeds: tuple[int, ...]
    episodes_per_peg: int = 4
    max_attempts: int = COLLECTION_MAX_ATTEMPTS
    """Attempts per demonstration slot; at large depth errors slots run out of them."""


@dataclass(frozen=True)
class ShieldSpec:
    """Cells evaluated behind the constraint shield in each mode; results in ``results_dir``."""

    cells: tuple[str, ...]
    modes: tuple[str, ...]
    results_dir: Path


@dataclass(frozen=True)
class Cell:
    """One training run and its evaluation."""

    policy: PolicySetup
    dataset: str
    seed: int
    collection: Collection

    @property
    def name(self) -> str:
        suffix = "" if self.collection.name == DEFAULT_COLLECTION else f"_{self.collection.name}"
        return f"{self.policy.name}_{self.dataset}{suffix}_s{self.seed}"


@dataclass(frozen=True)
class ExperimentSpec:
    """A parsed spec file. ``results_dir`` is the spec's folder; ``outputs_dir`` holds datasets,
    checkpoints and logs (not committed)."""

    path: Path
    outputs_dir: Path
    collections: dict[str, Collection]
    policies: dict[str, PolicySetup]
    evaluation: Evaluation
    cells: list[Cell] = field(default_factory=list)
    depth_sweep: DepthSweep | None = None
    shield: ShieldSpec | None = None

    @property
    def results_dir(self) -> Path:
        return self.path.parent

    @property
    def cells_dir(self) -> Path:
        return self.results_dir / "cells"

    def result_path(self, cell: Cell) -> Path:
        return self.cells_dir / f"{cell.name}.json"

    def select(self, names: list[str] | None) -> list[Cell]:
        """The cells called ``names`` (all when None), in spec order; unknown names are refused."""
        if not names:
            return list(self.cells)
        known = {c.name: c for c in self.cells}
        unknown = [n for n in names if n not in known]
        if unknown:
            raise SpecError(f"unknown cell(s) {unknown}; the spec has {sorted(known)}")
        return [c for c in self.cells if c.name in names]


def _build(kind: type[Any], name: str, table: dict, where: str) -> Any:
    """``kind`` (one of this module's dataclasses) from its TOML ``table``, named ``name`` if it has a name."""
    try:
        return kind(name=name, **table) if "name" in kind.__dataclass_fields__ else kind(**table)
    except TypeError as error:
        raise SpecError(f"{where}: {error}") from error


def _positive(value, what: str) -> None:
    if not isinstance(value, int) or value <= 0:
        raise SpecError(f"{what} must be a positive integer, got {value!r}")


def load_spec(path: str | Path, outputs_dir: str | Path | None = None) -> ExperimentSpec:
    """Parse and validate the spec at ``path``; ``outputs_dir`` overrides the spec's ``outputs``."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except OSError as error:
        raise SpecError(f"cannot read the experiment spec {path}: {error}") from error
    except tomllib.TOMLDecodeError as error:
        raise SpecError(f"{path} is not valid TOML: {error}") from error
    for key in ("outputs", "collections", "policies", "evaluation", "cells"):
        if key not in raw:
            raise SpecError(f"{path} has no [{key}] entry")
    collections = {
        n: _build(Collection, n, t, f"{path} [collections.{n}]") for n, t in raw["collections"].items()
    }
    for name, collection in collections.items():
        _positive(collection.max_attempts, f"[collections.{name}] max_attempts")
    policies = {}
    for name, table in raw["policies"].items():
        table = dict(table, args=tuple(table.get("args", ())))
        policy = _build(PolicySetup, name, table, f"{path} [policies.{name}]")
        for what in ("steps", "batch_size", "save_freq"):
            _positive(getattr(policy, what), f"[policies.{name}] {what}")
        policies[name] = policy
    evaluation = _build(Evaluation, "", raw["evaluation"], f"{path} [evaluation]")
    _positive(evaluation.episodes_per_peg, "[evaluation] episodes_per_peg")
    cells: list[Cell] = []
    for i, entry in enumerate(raw["cells"]):
        where = f"{path} [[cells]] entry {i}"
        unknown = set(entry) - {"policy", "datasets", "seeds", "collection"}
        if unknown:
            raise SpecError(f"{where}: unknown key(s) {sorted(unknown)}")
        policy = policies.get(entry.get("policy"))
        if policy is None:
            raise SpecError(f"{where}: policy {entry.get('policy')!r} is not one of {sorted(policies)}")
        collection = collections.get(entry.get("collection", DEFAULT_COLLECTION))
        if collection is None:
            raise SpecError(
                f"{where}: collection {entry.get('collection', DEFAULT_COLLECTION)!r} is not one of "
                f"{sorted(collections)}"
            )
        datasets = entry.get("datasets", [])
        for dataset in datasets:
            if dataset not in MODES:
                raise SpecError(f"{where}: dataset {dataset!r} is not one of {MODES}")
        for seed in entry.get("seeds", []):  # seed-major: both datasets of a seed run one after the other
            cells.extend(Cell(policy, dataset, int(seed), collection) for dataset in datasets)
    names = [c.name for c in cells]
    duplicated = sorted({n for n in names if names.count(n) > 1})
    if duplicated:
        raise SpecError(f"{path}: cells {duplicated} appear more than once")
    if not cells:
        raise SpecError(f"{path}: the spec has no cells")
    depth_sweep = None
    if "depth_sweep" in raw:
        table = raw["depth_sweep"]
        depth_sweep = _build(
            DepthSweep,
            "",
            dict(
                table,
                depth_bias_std_m=tuple(table.get("depth_bias_std_m", ())),
                seeds=tuple(table.get("seeds", ())),
            ),
            f"{path} [depth_sweep]",
        )
        _positive(depth_sweep.max_attempts, "[depth_sweep] max_attempts")
        if not depth_sweep.depth_bias_std_m or not depth_sweep.seeds:
            raise SpecError(f"{path} [depth_sweep] needs at least one depth_bias_std_m and one seed")
        if min(depth_sweep.depth_bias_std_m) < 0:
            raise SpecError(f"{path} [depth_sweep] depth_bias_std_m must be >= 0")
    shield = None
    if "shield" in raw:
        table = raw["shield"]
        unknown = set(table) - {"cells", "modes", "results"}
        if unknown or "results" not in table:
            raise SpecError(f"{path} [shield] needs cells, modes and results (got {sorted(table)})")
        shield = ShieldSpec(
            tuple(table.get("cells", ())),
            tuple(table.get("modes", SHIELD_MODES)),
            Path(os.path.normpath(path.parent / table["results"])),
        )
        bad_modes = [m for m in shield.modes if m not in SHIELD_MODES]
        if bad_modes:
            raise SpecError(f"{path} [shield] modes {bad_modes} are not among {SHIELD_MODES}")
        unknown_cells = sorted(set(shield.cells) - {c.name for c in cells})
        if unknown_cells or not shield.cells:
            raise SpecError(f"{path} [shield] cells {unknown_cells or '[]'} are not cells of the spec")
    outputs = Path(outputs_dir) if outputs_dir is not None else Path(raw["outputs"])
    return ExperimentSpec(path, outputs, collections, policies, evaluation, cells, depth_sweep, shield)
