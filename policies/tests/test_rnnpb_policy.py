"""The RNNPB policy plugin: config, model, training loss, noise, parametric bias, recurrent state,
checkpoints and processors, on the tiny dataset of ``conftest.py`` (no env needed)."""

import copy
import logging

import numpy as np
import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.policies.factory import (
    get_policy_class,
    make_policy,
    make_policy_config,
    make_pre_post_processors,
)
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE
from lerobot_policy_rnnpb import BinarizeActionProcessorStep, RNNPBConfig, RNNPBPolicy
from lerobot_policy_rnnpb.modeling_rnnpb import ImageAutoencoder, covariance_root, step_difference_covariance
from lerobot_policy_rnnpb.processor_rnnpb import check_dataset_stats
from torch import nn
from torch.utils.data import default_collate

CAMERA = f"{OBS_IMAGES}.endoscope"  # the camera of the conftest dataset
STEPS = 6  # sequence_length of the small configs: short prefixes keep the tests fast


@pytest.fixture(scope="module")
def meta(dataset_root) -> LeRobotDatasetMetadata:
    meta = LeRobotDatasetMetadata("local/rnnpb_tiny", root=dataset_root)
    assert meta.total_episodes == 2
    return meta


def small_config(**overrides) -> RNNPBConfig:
    """Short prefixes; the RNN stage from the first update unless ``autoencoder_steps`` says otherwise;
    every sequence trains with its episode's p_k unless ``pb_dropout`` says otherwise."""
    return RNNPBConfig(
        device="cpu", **{"sequence_length": STEPS, "autoencoder_steps": 0, "pb_dropout": 0.0, **overrides}
    )


def make_batch(
    meta, root, cfg: RNNPBConfig, episodes: list[int] | None = None, first_frames: bool = False
) -> dict:
    """Preprocessed batch of prefixes ending at the first, the third, a middle and the last frame of each
    episode (the first two padded before the episode's start); ``first_frames``: only the first."""
    dataset = LeRobotDataset(
        meta.repo_id, root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta), video_backend="pyav"
    )
    indices = []
    for ep in episodes if episodes is not None else range(meta.total_episodes):
        start, end = meta.episodes["dataset_from_index"][ep], meta.episodes["dataset_to_index"][ep]
        indices += [start] if first_frames else [start, start + 2, (start + end) // 2, end - 1]
    preprocessor, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    return preprocessor(default_collate([dataset[i] for i in indices]))


def observation(n: int, seed: int = 0) -> dict[str, torch.Tensor]:
    """A normalized env-style observation batch: image (n, 3, 96, 128), state (n, 8)."""
    g = torch.Generator().manual_seed(seed)
    return {CAMERA: torch.rand(n, 3, 96, 128, generator=g), OBS_STATE: torch.rand(n, 8, generator=g) * 2 - 1}


@pytest.fixture(scope="module")
def batch(meta, dataset_root) -> dict:
    return make_batch(meta, dataset_root, small_config())


def test_default_config_builds_the_papers_network(meta):
    cfg = make_policy_config("rnnpb", device="cpu")
    assert get_policy_class("rnnpb") is RNNPBPolicy
    policy = make_policy(cfg, ds_meta=meta)
    assert isinstance(policy, RNNPBPolicy)
    assert cfg.num_train_episodes == meta.total_episodes
    assert cfg.observation_delta_indices == cfg.action_delta_indices == list(range(-400, 1))
    assert cfg.autoencoder_steps > 0, "the autoencoder trains first"

    convs = [m for m in policy.autoencoder.encoder if isinstance(m, nn.Conv2d)]
    assert len(convs) == 5 and all(c.kernel_size == (3, 3) and c.stride == (2, 2) for c in convs)
    fc = [m.out_features for m in policy.autoencoder.encoder if isinstance(m, nn.Linear)]
    assert fc == [1024, 12]
    assert isinstance(policy.autoencoder.encoder[-1], nn.Sigmoid)
    assert isinstance(policy.autoencoder.decoder[-1], nn.Sigmoid)
    assert isinstance(policy.autoencoder.decoder[-2], nn.ConvTranspose2d), "no batch norm on the output layer"
    images = torch.rand(4, 3, 96, 128)
    policy.eval()
    assert policy.autoencoder.encode(images).shape == (4, 12)
    assert policy.autoencoder.decode(policy.autoencoder.encode(images)).shape == images.shape

    n_s, n_u, n_p = 12, 8, 4
    linear = [(m.in_features, m.out_features) for m in policy.rnn.modules() if isinstance(m, nn.Linear)]
    assert linear == [
        (n_u + n_s + n_p, 500),
        (500, 300),
        (300, 100),
        (100, 100),
        (100, 300),
        (300, 500),
        (500, n_s + cfg.action_horizon * n_u),
    ]
    paper_output = make_policy(make_policy_config("rnnpb", device="cpu", action_horizon=1), ds_meta=meta)
    assert paper_output.rnn.output_layers[-2].out_features == n_u + n_s
    assert (policy.rnn.lstm.input_size, policy.rnn.lstm.hidden_size, policy.rnn.lstm.num_layers) == (
        100,
        100,
        2,
    )
    assert all(isinstance(m, nn.Tanh) for m in list(policy.rnn.output_layers)[1::2])
    assert policy.parametric_bias.shape == (meta.total_episodes, n_p)
    assert torch.count_nonzero(policy.parametric_bias) == 0


def test_a_sequence_length_shorter_than_an_episode_is_reported(meta, caplog):
    longest_episode = max(meta.episodes["length"])
    with caplog.at_level(logging.WARNING):
        make_policy(small_config(sequence_length=longest_episode - 1), ds_meta=meta)
    assert "sequence_length" not in caplog.text, "prefixes of the longest episode fit"
    with caplog.at_level(logging.WARNING):
        make_policy(small_config(sequence_length=longest_episode - 2), ds_meta=meta)
    assert f"--policy.sequence_length={longest_episode - 1}" in caplog.text


def test_autoencoder_restores_odd_image_sizes():
    autoencoder = ImageAutoencoder((45, 61), (4, 8, 8), hidden_dim=32, latent_dim=5).eval()
    images = torch.rand(2, 3, 45, 61)
    latent = autoencoder.encode(images)
    assert latent.shape == (2, 5) and bool(((latent > 0) & (latent < 1)).all())
    assert autoencoder.decode(latent).shape == images.shape


def _gradients(policy: RNNPBPolicy, module: nn.Module) -> list[torch.Tensor | None]:
    return [p.grad for p in module.parameters()]


def test_two_stages_train_the_autoencoder_then_only_the_rnn(meta, batch):
    policy = make_policy(small_config(autoencoder_steps=1), ds_meta=meta)
    policy.train()
    assert policy.trains_autoencoder
    loss, info = policy(batch)
    assert loss.ndim == 0 and torch.isfinite(loss) and set(info) == {"reconstruction_loss"}
    loss.backward()
    assert policy.autoencoder.training
    for name, p in policy.autoencoder.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
    assert all(g is None for g in _gradients(policy, policy.rnn)) and policy.parametric_bias.grad is None
    assert policy.trains_autoencoder, "forward computes the loss only; update() advances the stage"
    policy.update()
    assert policy.noise_covariance_batches == 0 and not policy.trains_autoencoder

    policy.zero_grad(set_to_none=True)
    loss, info = policy(batch)
    assert set(info) == {"prediction_loss", "latent_loss", "action_loss"}
    assert all(isinstance(v, float) and np.isfinite(v) for v in info.values())
    loss.backward()
    assert not policy.autoencoder.training, "the frozen autoencoder runs on its batch-norm statistics"
    assert all(g is None for g in _gradients(policy, policy.autoencoder))
    assert any(g.abs().sum() > 0 for g in _gradients(policy, policy.rnn))
    assert policy.parametric_bias.grad.abs().sum() > 0
    assert policy.noise_covariance_batches == 0 and policy.training_updates == 1
    policy.update()
    assert policy.noise_covariance_batches == 1 and policy.training_updates == 2


def test_images_of_another_size_are_resized(meta, dataset_root):
    cfg = small_config(image_size=(48, 64))
    policy = make_policy(cfg, ds_meta=meta)
    loss, _ = policy(make_batch(meta, dataset_root, cfg, episodes=[0]))
    assert torch.isfinite(loss)
    policy.eval()
    assert policy.select_action(observation(2)).shape == (2, 8)


def test_parametric_bias_gradient_reaches_only_the_batch_episodes(meta, dataset_root):
    cfg = small_config()
    policy = make_policy(cfg, ds_meta=meta)
    for episode in range(meta.total_episodes):
        policy.zero_grad()
        loss, _ = policy(make_batch(meta, dataset_root, cfg, episodes=[episode]))
        loss.backward()
        grad = policy.parametric_bias.grad
        assert grad[episode].abs().sum() > 0
        others = [k for k in range(meta.total_episodes) if k != episode]
        assert torch.count_nonzero(grad[others]) == 0


def test_action_horizon_heads_learn_later_actions_where_the_prefix_has_them(meta, dataset_root, batch):
    n_s, n_u, horizon = 12, 8, 3
    policy = make_policy(small_config(action_horizon=horizon), ds_meta=meta)
    output = policy.rnn.output_layers[-2]
    assert output.out_features == n_s + horizon * n_u
    heads = [slice(n_s + h * n_u, n_s + (h + 1) * n_u) for h in range(horizon)]

    # A prefix that ends at an episode's first frame holds one action: a target for head 0 only.
    loss, _ = policy(make_batch(meta, dataset_root, policy.config, first_frames=True))
    loss.backward()
    assert output.weight.grad[heads[0]].abs().sum() > 0
    assert all(torch.count_nonzero(output.weight.grad[head]) == 0 for head in heads[1:])

    policy.zero_grad()
    policy(batch)[0].backward()
    assert all(output.weight.grad[head].abs().sum() > 0 for head in heads)
    policy.eval()
    assert policy.select_action(observation(2)).shape == (2, n_u)


def test_dropped_parametric_bias_trains_the_zero_input(meta, batch):
    """With pb_dropout=1 every sequence runs with p = 0: the same loss as zero biases, and no gradient to p."""
    dropped = make_policy(small_config(pb_dropout=1.0), ds_meta=meta)
    with torch.no_grad():
        dropped.parametric_bias.normal_()
    zero = make_policy(small_config(), ds_meta=meta)
    zero.load_state_dict(
        {**dropped.state_dict(), "parametric_bias": torch.zeros_like(dropped.parametric_bias)}
    )
    torch.manual_seed(0)
    loss, _ = dropped(batch)
    torch.manual_seed(0)
    zero_loss, _ = zero(batch)
    loss.backward()
    assert loss.item() == zero_loss.item()
    assert torch.count_nonzero(dropped.parametric_bias.grad) == 0


def _train_step(policy: RNNPBPolicy, optimizer: torch.optim.Optimizer, batch: dict) -> None:
    """One lerobot-train update: loss, backward, optimizer step, then the policy's ``update()``."""
    policy(batch)[0].backward()
    optimizer.step()
    optimizer.zero_grad()
    policy.update()


def test_weight_average_follows_the_second_stage_and_runs_at_execution(meta, batch):
    policy = make_policy(small_config(autoencoder_steps=1, ema_decay=0.9), ds_meta=meta)
    optimizer = torch.optim.Adam(policy.get_optim_params(), lr=1e-2)
    assert not any(p is q for p in policy.get_optim_params() for q in policy.rnn_average.parameters())
    policy.train()
    _train_step(policy, optimizer, batch)  # first stage: the average is not touched
    assert policy.averaged_updates == 0 and not policy.uses_average
    _train_step(policy, optimizer, batch)  # first second-stage update: a copy
    assert policy.averaged_updates == 1
    for average, current in zip(policy.rnn_average.parameters(), policy.rnn.parameters(), strict=True):
        assert torch.equal(average, current)
    assert torch.equal(policy.parametric_bias_average, policy.parametric_bias)
    before = [p.clone() for p in policy.rnn_average.parameters()]
    _train_step(policy, optimizer, batch)  # then the decay of update 1 is min(0.9, 2 / 11)
    weight = 1 - 2 / 11
    for average, old, current in zip(
        policy.rnn_average.parameters(), before, policy.rnn.parameters(), strict=True
    ):
        torch.testing.assert_close(average, old + weight * (current - old))
        assert not torch.equal(average, current)

    policy.eval()
    obs = observation(2)
    action = policy.select_action(obs)
    policy.reset()
    latent = policy.autoencoder.encode(obs[CAMERA])
    x = torch.cat([latent, obs[OBS_STATE], torch.zeros(2, 4)], dim=-1)[:, None]
    expected, _ = policy.rnn_average(x)
    torch.testing.assert_close(action, expected[:, 0, 12:20])
    last, _ = policy.rnn(x)
    assert not torch.allclose(action, last[:, 0, 12:20])


def test_without_weight_average_execution_runs_the_last_weights(meta, batch):
    policy = make_policy(small_config(ema_decay=0.0), ds_meta=meta)
    optimizer = torch.optim.Adam(policy.get_optim_params(), lr=1e-2)
    policy.train()
    _train_step(policy, optimizer, batch)
    assert policy.averaged_updates == 0 and not policy.uses_average
    policy.eval()
    obs = observation(2)
    x = torch.cat([policy.autoencoder.encode(obs[CAMERA]), obs[OBS_STATE], torch.zeros(2, 4)], dim=-1)[
        :, None
    ]
    torch.testing.assert_close(policy.select_action(obs), policy.rnn(x)[0][:, 0, 12:20])


def test_cached_latents_equal_encoding_every_frame(meta, dataset_root):
    """The second stage caches latents by dataset index; overlapping prefixes must read the right ones."""
    cfg = small_config()
    dataset = LeRobotDataset(
        meta.repo_id,
        root=dataset_root,
        delta_timestamps=resolve_delta_timestamps(cfg, meta),
        video_backend="pyav",
    )
    preprocessor, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    start = int(meta.episodes["dataset_from_index"][1])
    first = preprocessor(default_collate([dataset[i] for i in (start + 3, start + 9)]))
    second = preprocessor(default_collate([dataset[i] for i in (start + 5, start + 12)]))
    policy = make_policy(cfg, ds_meta=meta).eval()
    policy(first)  # caches frames start .. start + 9
    cached, _ = policy(second)  # frames start .. start + 12, partly cached
    uncached, _ = policy({key: value for key, value in second.items() if key != "index"})
    torch.testing.assert_close(cached, uncached, rtol=0, atol=1e-7)


def test_step_difference_covariance_of_a_known_sequence():
    increments = torch.tensor([[1.0, 0.0], [-1.0, 2.0], [3.0, 1.0], [0.5, -1.0]])
    z = torch.cat([torch.zeros(1, 2), increments.cumsum(0)])[None]  # (1, 5, 2)
    padded = torch.cat([z, torch.full((1, 2, 2), 1e6)], dim=1)  # two padded frames of garbage
    valid = torch.tensor([[True] * 5 + [False] * 2])
    covariance, n = step_difference_covariance(torch.cat([padded, padded + 1]), torch.cat([valid, valid]))
    assert n == 8
    expected = torch.from_numpy(np.cov(torch.cat([increments, increments]).numpy().T)).float()
    torch.testing.assert_close(covariance, expected)
    zero, n = step_difference_covariance(z[:, :2], torch.ones(1, 2, dtype=torch.bool))
    assert n == 1 and torch.count_nonzero(zero) == 0


def test_noise_root_reproduces_a_singular_covariance():
    a = torch.tensor([[1.0, 2.0, 0.0], [0.5, -1.0, 0.0]])
    sigma = a.T @ a  # rank 2, the third dimension never moves
    root = covariance_root(sigma)
    torch.testing.assert_close(root @ root.T, sigma, atol=1e-5, rtol=1e-5)
    g = torch.Generator().manual_seed(0)
    samples = 0.3 * torch.randn(200_000, 3, generator=g) @ root.T
    torch.testing.assert_close(torch.cov(samples.T), 0.09 * sigma, atol=5e-3, rtol=2e-2)
    assert torch.count_nonzero(samples[:, 2]) == 0


def test_training_updates_the_noise_covariance_from_the_batch(meta, dataset_root, batch):
    policy = make_policy(small_config(), ds_meta=meta)
    policy.train()
    other = make_batch(meta, dataset_root, small_config(), episodes=[1])

    def covariance(b: dict) -> torch.Tensor:
        """Step-difference covariance of (s, u) over the valid frames, with the frozen autoencoder."""
        with torch.no_grad():
            latent = (
                policy.autoencoder.eval().encode(b[CAMERA].flatten(0, 1)).reshape(*b[CAMERA].shape[:2], -1)
            )
        valid = ~(b[f"{CAMERA}_is_pad"] | b[f"{OBS_STATE}_is_pad"] | b[f"{ACTION}_is_pad"])
        return step_difference_covariance(torch.cat([latent, b[OBS_STATE]], dim=-1), valid)[0]

    first, second = covariance(batch), covariance(other)
    assert not torch.allclose(first, second)
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-2)
    _train_step(policy, optimizer, batch)
    torch.testing.assert_close(policy.noise_covariance, first)
    _train_step(policy, optimizer, other)
    torch.testing.assert_close(policy.noise_covariance, torch.lerp(first, second, 0.05))
    assert policy.noise_covariance_batches == 2

    policy.eval()  # validation: no update, no noise
    before = policy.noise_covariance.clone()
    assert policy(batch)[0] == policy(batch)[0]
    assert torch.equal(policy.noise_covariance, before) and policy.noise_covariance_batches == 2


def test_forward_and_select_action_leave_the_batch_unchanged(meta, batch):
    policy = make_policy(small_config(), ds_meta=meta)
    original = copy.deepcopy(batch)
    policy.train()
    policy(batch)[0].backward()
    policy.eval()
    policy(batch)
    obs = observation(2)
    obs_original = copy.deepcopy(obs)
    policy.select_action(obs)
    for before, after in ((original, batch), (obs_original, obs)):
        assert before.keys() == after.keys()
        for key, value in before.items():
            if isinstance(value, torch.Tensor):
                assert after[key].dtype == value.dtype and torch.equal(after[key], value), key
            else:
                assert after[key] == value, key


def test_padded_frames_do_not_reach_the_loss(meta, batch):
    obs_pad, action_pad = batch[f"{CAMERA}_is_pad"], batch[f"{ACTION}_is_pad"]
    assert obs_pad.any() and not obs_pad.all() and action_pad.any() and not action_pad.all()
    assert not obs_pad[:, -1].any(), "the sampled frame itself is never padding"
    policy = make_policy(small_config(), ds_meta=meta).eval()
    perturbed = dict(batch)
    perturbed[ACTION] = torch.where(action_pad[..., None], 5.0, batch[ACTION])
    perturbed[OBS_STATE] = torch.where(obs_pad[..., None], -5.0, batch[OBS_STATE])
    perturbed[CAMERA] = torch.where(obs_pad[..., None, None, None], 1.0 - batch[CAMERA], batch[CAMERA])
    loss, info = policy(batch)
    loss_perturbed, info_perturbed = policy(perturbed)
    torch.testing.assert_close(loss_perturbed, loss, rtol=0, atol=1e-6)
    assert info_perturbed == pytest.approx(info, abs=1e-6)


def test_pad_masks_survive_an_episode_filter(meta, dataset_root):
    """lerobot #2610: delta timestamps with ``episodes=`` once marked every frame as padding."""
    cfg = small_config()
    dataset = LeRobotDataset(
        meta.repo_id,
        root=dataset_root,
        episodes=[1],
        video_backend="pyav",
        delta_timestamps=resolve_delta_timestamps(cfg, meta),
    )
    first, last = dataset[0], dataset[len(dataset) - 1]
    assert int(first["episode_index"]) == 1 and int(first["frame_index"]) == 0
    for key in (CAMERA, OBS_STATE, ACTION):
        assert first[f"{key}_is_pad"].tolist() == [True] * STEPS + [False], key
        assert not last[f"{key}_is_pad"].any(), key


def test_reset_clears_the_recurrent_state_and_it_follows_the_eval_batch(meta):
    policy = make_policy(small_config(), ds_meta=meta).eval()
    obs = observation(3)
    assert policy.recurrent_state is None
    first = policy.select_action(obs)
    h, c = policy.recurrent_state
    assert first.shape == (3, 8) and h.shape == c.shape == (2, 3, 100)
    second = policy.select_action(obs)
    assert not torch.equal(first, second), "the LSTM state is carried from call to call"
    with pytest.raises(RuntimeError, match="reset"):
        policy.select_action(observation(2))
    policy.reset()
    assert policy.recurrent_state is None
    assert torch.equal(policy.select_action(obs), first)
    policy.reset()
    assert policy.predict_action_chunk(observation(2)).shape == (2, 10, 8)


def test_select_action_executes_head_0_or_the_temporal_ensemble_of_the_chunks(meta):
    obs = [observation(2, seed=0), observation(2, seed=1)]
    plain = make_policy(small_config(temporal_ensemble_coeff=None), ds_meta=meta).eval()
    chunks = [plain.predict_action_chunk(o) for o in obs]  # (2, H, N_u) at steps 0 and 1
    plain.reset()
    for o, chunk in zip(obs, chunks, strict=True):
        torch.testing.assert_close(plain.select_action(o), chunk[:, 0])

    coeff = 0.5
    ensembled = make_policy(small_config(temporal_ensemble_coeff=coeff), ds_meta=meta).eval()
    ensembled.load_state_dict(plain.state_dict())
    for _ in range(2):  # reset() clears the ensemble with the LSTM state
        torch.testing.assert_close(ensembled.select_action(obs[0]), chunks[0][:, 0])
        # Step 1 averages step 0's prediction of a_1 (the older one, weight 1) and step 1's (weight e^-coeff).
        weight = torch.exp(torch.tensor(-coeff))
        expected = (chunks[0][:, 1] + weight * chunks[1][:, 0]) / (1 + weight)
        torch.testing.assert_close(ensembled.select_action(obs[1]), expected)
        ensembled.reset()


def test_eval_mode_lays_the_kernels_out_channels_last_with_the_same_actions(meta):
    policy = make_policy(small_config(), ds_meta=meta).eval()
    kernels = [p for p in policy.autoencoder.parameters() if p.dim() == 4]
    assert kernels and all(k.is_contiguous(memory_format=torch.channels_last) for k in kernels)
    obs = observation(2)
    with torch.inference_mode():
        channels_last = policy.select_action(obs)
    for kernel in kernels:
        kernel.data = kernel.data.contiguous()
    policy.reset()
    with torch.inference_mode():
        contiguous = policy.select_action(obs)
    assert torch.equal(channels_last, contiguous)
    policy.eval().train()  # back to the layout LeRobot's optimizer checkpoint needs
    assert all(k.is_contiguous() for k in kernels)


def test_execution_pb_choices(meta, batch):
    policy = make_policy(small_config(), ds_meta=meta)
    with torch.no_grad():
        policy.parametric_bias.copy_(torch.arange(8.0).reshape(2, 4))
    assert torch.equal(policy.execution_pb(), torch.zeros(4))
    policy.config.execution_pb_episode = 1
    assert torch.equal(policy.execution_pb(), torch.tensor([4.0, 5.0, 6.0, 7.0]))
    policy.config.execution_pb_episode = None
    policy.config.execution_pb = [0.5, 0.0, -0.5, 1.0]
    assert torch.equal(policy.execution_pb(), torch.tensor([0.5, 0.0, -0.5, 1.0]))
    policy.config.execution_pb = None
    policy.config.execution_pb_episode = 0
    with torch.no_grad():
        policy.parametric_bias_average.copy_(-policy.parametric_bias)
        policy.averaged_updates.fill_(1)
    assert torch.equal(policy.execution_pb(), -torch.arange(4.0)), "execution reads the averaged p"
    with pytest.raises(ValueError, match="not a training episode"):
        make_policy(small_config(execution_pb_episode=2), ds_meta=meta)


def test_save_and_load_round_trip_is_exact(meta, batch, tmp_path):
    cfg = small_config(execution_pb_episode=1, autoencoder_steps=1)
    policy = make_policy(cfg, ds_meta=meta)
    optimizer = torch.optim.Adam(policy.get_optim_params(), lr=1e-3)
    policy.train()
    for _ in range(3):
        _train_step(policy, optimizer, batch)
    assert torch.count_nonzero(policy.parametric_bias) > 0
    assert policy.training_updates == 3 and policy.averaged_updates == 2
    policy.save_pretrained(tmp_path)
    preprocessor, postprocessor = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    preprocessor.save_pretrained(tmp_path)
    postprocessor.save_pretrained(tmp_path)

    loaded = RNNPBPolicy.from_pretrained(tmp_path)
    assert loaded.config.num_train_episodes == meta.total_episodes
    assert loaded.config.execution_pb_episode == 1
    original, restored = policy.state_dict(), loaded.state_dict()
    assert original.keys() == restored.keys()
    for key in original:
        assert torch.equal(original[key], restored[key]), key

    loaded_pre, loaded_post = make_pre_post_processors(loaded.config, pretrained_path=str(tmp_path))
    assert any(isinstance(step, BinarizeActionProcessorStep) for step in loaded_post.steps)
    policy.eval()
    policy.reset()
    mean_state = torch.from_numpy(meta.stats[OBS_STATE]["mean"]).float()
    raw = {CAMERA: torch.rand(2, 3, 96, 128), OBS_STATE: mean_state.repeat(2, 1)}
    for _ in range(3):
        a = postprocessor(policy.select_action(preprocessor(dict(raw))))
        b = loaded_post(loaded.select_action(loaded_pre(dict(raw))))
        assert torch.equal(a, b)
    assert set(torch.unique(a[:, 6:]).tolist()) <= {0.0, 1.0}


def test_binarize_step_thresholds_only_its_dims():
    step = BinarizeActionProcessorStep(indices=[6, 7], threshold=0.5)
    action = torch.tensor([[0.01, -0.02, 0.03, 0.04, 0.05, 0.06, 0.49, 0.51]])
    before = action.clone()
    out = step.action(action)
    assert torch.equal(out, torch.tensor([[0.01, -0.02, 0.03, 0.04, 0.05, 0.06, 0.0, 1.0]]))
    assert torch.equal(action, before)
    assert torch.equal(BinarizeActionProcessorStep().action(action), action)


def test_processors_refuse_missing_or_mismatched_stats(meta):
    cfg = small_config()
    make_policy(cfg, ds_meta=meta)  # fills the features
    with pytest.raises(ValueError, match="needs the dataset statistics"):
        make_pre_post_processors(cfg, dataset_stats=None)
    stats = copy.deepcopy(meta.stats)
    del stats[ACTION]["max"]
    with pytest.raises(ValueError, match=ACTION):
        check_dataset_stats(cfg, stats)
    stats = copy.deepcopy(meta.stats)
    stats[OBS_STATE]["min"] = stats[OBS_STATE]["min"][:6]
    with pytest.raises(ValueError, match="shape"):
        check_dataset_stats(cfg, stats)
    check_dataset_stats(cfg, meta.stats)


@pytest.mark.parametrize(
    "overrides",
    [
        {"n_obs_steps": 2},
        {"sequence_length": 0},
        {"pb_dim": 0},
        {"conv_channels": ()},
        {"image_size": (96,)},
        {"execution_pb": [0.0, 0.0]},
        {"execution_pb": [0.0] * 4, "execution_pb_episode": 0},
        {"execution_pb_episode": 3, "num_train_episodes": 3},
        {"noise_covariance_momentum": 0.0},
        {"noise_scale": -0.1},
        {"binary_action_indices": (6, 6)},
        {"optimizer_lr": 0.0},
        {"autoencoder_steps": -1},
        {"reconstruction_frames": 0},
        {"pb_dropout": -0.1},
        {"pb_dropout": 1.5},
        {"action_horizon": 0},
        {"ema_decay": -0.1},
        {"ema_decay": 1.0},
    ],
    ids=str,
)
def test_invalid_config_raises(overrides):
    with pytest.raises(ValueError):
        RNNPBConfig(device="cpu", **overrides)


WRIST = f"{OBS_IMAGES}.wrist"
ACTION_FEATURES = {ACTION: PolicyFeature(FeatureType.ACTION, (8,))}


def _features(**extra: PolicyFeature) -> dict[str, PolicyFeature]:
    """The FLS inputs (endoscope, state) plus ``extra``."""
    camera = PolicyFeature(FeatureType.VISUAL, (3, 96, 128))
    return {CAMERA: camera, OBS_STATE: PolicyFeature(FeatureType.STATE, (8,)), **extra}


@pytest.mark.parametrize(
    ("inputs", "overrides", "match"),
    [
        (_features(**{WRIST: PolicyFeature(FeatureType.VISUAL, (3, 96, 128))}), {}, "image_key"),
        (_features(), {"image_key": WRIST}, "not a camera"),
        ({CAMERA: PolicyFeature(FeatureType.VISUAL, (3, 96, 128))}, {}, OBS_STATE),
        (_features(), {"binary_action_indices": (8,)}, "out of range"),
    ],
    ids=["two cameras", "unknown camera", "no state", "binary index"],
)
def test_validate_features_names_the_fix(inputs, overrides, match):
    cfg = RNNPBConfig(device="cpu", input_features=inputs, output_features=ACTION_FEATURES, **overrides)
    with pytest.raises(ValueError, match=match):
        cfg.validate_features()


def test_a_second_camera_is_accepted_with_image_key():
    cfg = RNNPBConfig(
        device="cpu",
        image_key=CAMERA,
        num_train_episodes=2,
        output_features=ACTION_FEATURES,
        input_features=_features(**{WRIST: PolicyFeature(FeatureType.VISUAL, (3, 64, 64))}),
    )
    policy = RNNPBPolicy(cfg).eval()
    obs = observation(1) | {WRIST: torch.rand(1, 3, 64, 64)}
    assert policy.select_action(obs).shape == (1, 8)
