"""FLS peg transfer in MuJoCo: dual-Panda scene, port-constrained IK, gymnasium env and scripted oracle.

Importing the package registers the gymnasium env ``lerobot_fls/PegTransfer-v0``.
"""

from gymnasium.envs.registration import register, registry

ENV_ID = "lerobot_fls/PegTransfer-v0"
MAX_EPISODE_STEPS = 400  # 40 s at 10 Hz: the simulated surgeon takes 24-35 s, the oracle 13 s

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="lerobot_fls.env:PegTransferEnv", max_episode_steps=MAX_EPISODE_STEPS)
