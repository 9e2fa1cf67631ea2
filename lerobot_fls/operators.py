"""Operators of a demonstration: the protocol collection drives them through, and the scripted oracle as one.

What collection asks of an operator is LeRobot's ``Teleoperator`` plus the start and end of a demonstration.

Collection (``lerobot_fls.collect``) drives any operator through this protocol alone, so a real input
device, the simulated surgeon or the scripted oracle take each other's place without a change there:

1. ``start_demonstration(env, seed)`` after every ``env.reset``: the operator sees the scene (a
   simulated one may read the env's physics; a person looks at the endoscope image) and, where it has
   randomness, restarts it from ``seed``.
2. Every 0.1 s step: ``get_action()`` (the command u, keyed by ``U_NAMES``: device positions in the
   board frame (m) and jaw commands), then ``env.step``, then ``send_feedback(...)`` with the forces
   along z on the devices (N, keyed by ``FEEDBACK_NAMES``) in Constrained collection.
3. ``demonstration_status()`` after each step: ``done`` once the operator has finished or given up,
   ``failed`` if it says the demonstration failed, ``notes`` for the episode record.

The operator is built from its ``TeleoperatorConfig`` by LeRobot's ``make_teleoperator_from_config``.
Two come with the project: ``lerobot_fls.surgeon.SimulatedSurgeon`` (type ``fls_simulated_surgeon``)
and ``ScriptedOracleOperator`` below (``fls_scripted_oracle``).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
from lerobot.teleoperators.config import TeleoperatorConfig
from lerobot.teleoperators.teleoperator import Teleoperator

from lerobot_fls.constants import FEEDBACK_NAMES, U_NAMES
from lerobot_fls.env import PegTransferEnv
from lerobot_fls.errors import OperatorError
from lerobot_fls.oracle import ScriptedOracle


class DemonstrationStatus(NamedTuple):
    """Where a demonstration stands, as the operator says."""

    done: bool
    failed: bool
    notes: dict  # JSON-serialisable details kept in the episode's record (e.g. grasp attempts per arm)


@runtime_checkable
class DemonstrationOperator(Protocol):
    """A LeRobot ``Teleoperator`` that also starts and ends demonstrations (the module docstring)."""

    def connect(self, calibrate: bool = True) -> None: ...

    def disconnect(self) -> None: ...

    def start_demonstration(self, env: PegTransferEnv, seed: int) -> None: ...

    def get_action(self) -> dict[str, float]: ...

    def send_feedback(self, feedback: dict[str, float]) -> None: ...

    def demonstration_status(self) -> DemonstrationStatus: ...


def action_to_u(action: dict[str, float]) -> np.ndarray:
    """The command u (8,) float32 from an operator's action dict; a missing key is named."""
    missing = [name for name in U_NAMES if name not in action]
    if missing:
        raise OperatorError(f"the operator's action lacks {missing}; it must hold {U_NAMES}")
    return np.array([action[name] for name in U_NAMES], dtype=np.float32)


@dataclass
class SimulatedOperatorConfig(TeleoperatorConfig):
    """Base config of the operators that live in the simulation: nothing to calibrate, so LeRobot's
    calibration folder points at a private temporary folder instead of ``$HOME``."""

    def __post_init__(self) -> None:
        if self.calibration_dir is None:
            self.calibration_dir: Path | None = Path(tempfile.gettempdir()) / "lerobot_fls_calibration"


@TeleoperatorConfig.register_subclass("fls_scripted_oracle")
@dataclass
class ScriptedOracleOperatorConfig(SimulatedOperatorConfig):
    """The scripted oracle as an operator; it has no parameters of its own."""


class SimulatedOperator(Teleoperator):
    """The Teleoperator side of an operator that lives in the simulation: nothing to connect, calibrate
    or configure; commands keyed by ``U_NAMES``, feedback by ``FEEDBACK_NAMES``."""

    def __init__(self, config: TeleoperatorConfig) -> None:
        super().__init__(config)
        self._connected = False

    @property
    def action_features(self) -> dict:
        return {name: float for name in U_NAMES}

    @property
    def feedback_features(self) -> dict:
        return {name: float for name in FEEDBACK_NAMES}

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self, calibrate: bool = True) -> None:
        self._connected = True

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        """Nothing to calibrate: the devices map 1:1 onto the tip targets in the board frame."""

    def configure(self) -> None:
        """Nothing to configure."""

    def disconnect(self) -> None:
        self._connected = False


class ScriptedOracleOperator(SimulatedOperator):
    """``lerobot_fls.oracle.ScriptedOracle`` behind the operator protocol: it plans from privileged state,
    feels no feedback (its commands ignore ``send_feedback``) and is done when its plan is."""

    config_class = ScriptedOracleOperatorConfig
    name = "fls_scripted_oracle"

    def __init__(self, config: ScriptedOracleOperatorConfig) -> None:
        super().__init__(config)
        self.oracle: ScriptedOracle | None = None

    def start_demonstration(self, env: PegTransferEnv, seed: int) -> None:
        self.oracle = ScriptedOracle(env)

    def _started_oracle(self) -> ScriptedOracle:
        if self.oracle is None:
            raise OperatorError("no demonstration in progress: call start_demonstration(env, seed) first")
        return self.oracle

    def get_action(self) -> dict[str, float]:
        return dict(zip(U_NAMES, self._started_oracle().act().tolist(), strict=True))

    def send_feedback(self, feedback: dict[str, float]) -> None:
        """Ignored: the oracle's plan does not yield to forces."""

    def demonstration_status(self) -> DemonstrationStatus:
        return DemonstrationStatus(done=self._started_oracle().phase == "done", failed=False, notes={})
