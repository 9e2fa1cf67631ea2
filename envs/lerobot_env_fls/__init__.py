"""LeRobot env plugin for the FLS peg-transfer task.

LeRobot's ``register_third_party_plugins()`` imports every installed distribution whose name
starts with ``lerobot_env_``; importing this package registers ``--env.type=fls``.
"""

from lerobot_env_fls.configs import FLSEnvConfig

__all__ = ["FLSEnvConfig"]
