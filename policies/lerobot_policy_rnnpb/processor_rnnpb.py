"""Pre- and post-processing of the RNNPB policy.

Pre: rename -> add batch dim -> device -> normalize (images as they are, state and action min-max to
[-1, 1]). Post: unnormalize -> binarize the open/close dims -> cpu. The normalizer's stats are saved
with the pipelines, so a checkpoint carries its normalization.
"""

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from lerobot.configs import FeatureType, NormalizationMode, PipelineFeatureType, PolicyFeature
from lerobot.processor import (
    PolicyAction,
    PolicyActionProcessorStep,
    PolicyProcessorPipeline,
    ProcessorStepRegistry,
)
from lerobot.processor.factory import make_default_policy_processor_steps, make_policy_processor_pipelines

from .configuration_rnnpb import RNNPBConfig

STATS_NEEDED = {
    NormalizationMode.MEAN_STD: ("mean", "std"),
    NormalizationMode.MIN_MAX: ("min", "max"),
    NormalizationMode.QUANTILES: ("q01", "q99"),
    NormalizationMode.QUANTILE10: ("q10", "q90"),
}
"""The dataset statistics each normalization mode reads."""


@ProcessorStepRegistry.register("rnnpb_binarize_action_processor")
@dataclass
class BinarizeActionProcessorStep(PolicyActionProcessorStep):
    """Open/close action dims to {0, 1}: a value above ``threshold`` becomes 1 (closed), any other 0.

    Acts on unnormalized actions (B, N_u); the other dims pass through unchanged.
    """

    indices: list[int] = field(default_factory=list)
    threshold: float = 0.5

    def action(self, action: PolicyAction) -> PolicyAction:
        if not self.indices:
            return action
        out = action.clone()
        out[..., self.indices] = (action[..., self.indices] > self.threshold).to(action.dtype)
        return out

    def get_config(self) -> dict[str, Any]:
        return {"indices": list(self.indices), "threshold": self.threshold}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


def check_dataset_stats(config: RNNPBConfig, dataset_stats: dict[str, dict[str, Any]] | None) -> None:
    """Raises ValueError unless every normalized input and output has its statistics, shaped as the feature.

    Without this, LeRobot's normalizer passes a feature with no statistics through unchanged and the
    policy would run on unnormalized values.
    """
    features = {**config.input_features, **config.output_features}
    for key, feature in features.items():
        mode = config.normalization_mapping.get(feature.type.value, NormalizationMode.IDENTITY)
        if mode is NormalizationMode.IDENTITY:
            continue
        stats = (dataset_stats or {}).get(key) or {}
        missing = [name for name in STATS_NEEDED[mode] if name not in stats]
        if missing:
            raise ValueError(f"{mode.value} normalization of {key} needs the dataset statistics {missing}")
        expected = feature.shape[:1] if feature.type is FeatureType.VISUAL else feature.shape
        for name in STATS_NEEDED[mode]:
            shape = np.shape(stats[name])
            if shape[: len(expected)] != tuple(expected) or int(np.prod(shape)) != int(np.prod(expected)):
                raise ValueError(
                    f"statistic {key}.{name} has shape {shape}, the feature {tuple(feature.shape)}"
                )


def make_rnnpb_pre_post_processors(
    config: RNNPBConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """The RNNPB pipelines (see the module docstring); raises ValueError when ``dataset_stats`` lack a
    statistic the normalization needs (see ``check_dataset_stats``)."""
    check_dataset_stats(config, dataset_stats)
    steps = make_default_policy_processor_steps(config, dataset_stats)
    binarize = BinarizeActionProcessorStep(
        indices=list(config.binary_action_indices), threshold=config.binary_action_threshold
    )
    return make_policy_processor_pipelines(
        input_steps=[steps.rename_observations, steps.add_batch_dim, steps.to_device, steps.normalize],
        output_steps=[steps.unnormalize, binarize, steps.to_cpu],
    )
