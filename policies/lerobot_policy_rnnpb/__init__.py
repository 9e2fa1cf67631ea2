"""LeRobot policy plugin: the RNNPB policy (``--policy.type=rnnpb``).

LeRobot's ``register_third_party_plugins()`` imports every installed distribution whose name starts
with ``lerobot_policy_``; importing this package registers the config type and the processor step
that a saved postprocessor names, so ``lerobot-train`` and ``lerobot-eval`` find both.
"""

from lerobot_policy_rnnpb.configuration_rnnpb import RNNPBConfig
from lerobot_policy_rnnpb.modeling_rnnpb import RNNPBPolicy
from lerobot_policy_rnnpb.processor_rnnpb import BinarizeActionProcessorStep, make_rnnpb_pre_post_processors

__all__ = ["BinarizeActionProcessorStep", "RNNPBConfig", "RNNPBPolicy", "make_rnnpb_pre_post_processors"]
