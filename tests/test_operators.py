"""Operators: LeRobot builds them from their configs, and collection drives any of them the same way."""

import json

import numpy as np
import pytest
from lerobot.teleoperators.utils import make_teleoperator_from_config

from lerobot_fls.collect import SIDECAR, collect
from lerobot_fls.constants import U_NAMES
from lerobot_fls.env import PegTransferEnv
from lerobot_fls.errors import OperatorError
from lerobot_fls.operators import (
    FEEDBACK_NAMES,
    DemonstrationOperator,
    ScriptedOracleOperator,
    ScriptedOracleOperatorConfig,
    action_to_u,
)
from lerobot_fls.surgeon import SimulatedSurgeon, SimulatedSurgeonConfig


@pytest.mark.parametrize(
    "config, device",
    [
        (SimulatedSurgeonConfig(seed=1), SimulatedSurgeon),
        (ScriptedOracleOperatorConfig(), ScriptedOracleOperator),
    ],
)
def test_lerobot_builds_each_operator_from_its_config(config, device):
    operator = make_teleoperator_from_config(config)
    assert type(operator) is device and isinstance(operator, DemonstrationOperator)
    assert tuple(operator.action_features) == U_NAMES and list(operator.feedback_features) == list(
        FEEDBACK_NAMES
    )


def test_the_surgeon_yields_to_a_feedback_force_along_z():
    env = PegTransferEnv()
    pushed, free = (make_teleoperator_from_config(SimulatedSurgeonConfig(seed=0)) for _ in range(2))
    for surgeon in (pushed, free):
        env.reset(seed=0, options={"source_peg": 0})
        surgeon.start_demonstration(env, seed=0)
    lift = {"left_force_z_n": 0.0, "right_force_z_n": 2.0}
    for _ in range(10):
        u_pushed, u_free = action_to_u(pushed.get_action()), action_to_u(free.get_action())
        pushed.send_feedback(lift)
    env.close()
    assert u_pushed[5] > u_free[5] + 0.005  # the right device went up by several mm
    np.testing.assert_allclose(u_pushed[[0, 1, 3, 4]], u_free[[0, 1, 3, 4]], atol=1e-9)  # x, y untouched
    assert not pushed.demonstration_status().done


def test_an_action_without_every_command_name_is_refused():
    with pytest.raises(OperatorError, match="right_jaw_closed"):
        action_to_u({name: 0.0 for name in U_NAMES[:-1]})


def test_collection_runs_the_scripted_oracle_through_the_same_protocol(tmp_path, exemplar):
    _, constraints, _ = exemplar
    report = collect(
        "constrained",
        constraints,
        tmp_path / "oracle",
        "local/oracle",
        episodes_per_peg=1,
        progress=False,
        operator=ScriptedOracleOperatorConfig(),
    )
    assert report.kept == 3 and sum(report.failures_per_peg.values()) == 0
    sidecar = json.loads((tmp_path / "oracle" / SIDECAR).read_text())
    assert sidecar["protocol"]["operator"]["type"] == "fls_scripted_oracle"
    assert all(e["success"] and "grasp_attempts" not in e for e in sidecar["episodes"])
