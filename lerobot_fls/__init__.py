"""FLS peg transfer in MuJoCo: dual-Panda scene, port-constrained IK, gymnasium env and scripted oracle.

Importing the package registers the gymnasium env ``lerobot_fls/PegTransfer-v0``.
"""

from gymnasium.envs.registration import register, registry

from lerobot_fls.constants import EPISODE_STEPS

ENV_ID = "lerobot_fls/PegTransfer-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="lerobot_fls.env:PegTransferEnv", max_episode_steps=EPISODE_STEPS)


def __getattr__(name: str):
    """The operators, for LeRobot's ``make_teleoperator_from_config`` (which looks for a config's device
    class in this package); imported on first use, so that importing the package stays light."""
    if name == "SimulatedSurgeon":
        from lerobot_fls.surgeon import SimulatedSurgeon

        return SimulatedSurgeon
    if name == "ScriptedOracleOperator":
        from lerobot_fls.operators import ScriptedOracleOperator

        return ScriptedOracleOperator
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
