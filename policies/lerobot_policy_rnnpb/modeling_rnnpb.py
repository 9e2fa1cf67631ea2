"""RNNPB policy: image autoencoder + LSTM with parametric bias, predicting (s_{t+1}, u_{t+1}).

Shapes: B batch, T = ``sequence_length`` (a training sample holds T + 1 frames), N_s latent, N_x state, N_u action,
N_p parametric bias, D = N_s + N_x (the noised inputs z = (s, u)).
"""

from __future__ import annotations

import copy
import logging
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.policies.act.modeling_act import ACTTemporalEnsembler
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import Tensor, nn

from .configuration_rnnpb import RNNPBConfig

if TYPE_CHECKING:
    from lerobot.datasets import LeRobotDatasetMetadata

EPISODE_INDEX = "episode_index"
"""Batch key of each sample's episode (B,) int64: the row of the parametric-bias table."""
FRAME_INDEX = "index"
"""Batch key of each sample's last frame (B,) int64: its index in the whole dataset."""
PAD_SUFFIX = "_is_pad"
"""``<key>_is_pad`` (B, T) bool marks frames past an episode's end, copies of its last frame."""

RecurrentState = tuple[Tensor, Tensor]
"""LSTM (h, c), each (lstm_layers, B, lstm_dim)."""


def conv_output_size(size: int) -> int:
    """Output length of a kernel-3, stride-2, padding-1 convolution along an axis of ``size`` pixels."""
    return (size + 1) // 2


class UnflattenChannelsLast(nn.Unflatten):
    """(N, C * H * W) -> (N, C, H, W) stored channels-last, the layout the CPU's convolutions run fastest in
    (a first-stage update of the default autoencoder takes about 20 % less time than in NCHW)."""

    def forward(self, x: Tensor) -> Tensor:
        return super().forward(x).contiguous(memory_format=torch.channels_last)


class ImageAutoencoder(nn.Module):
    """Convolutional autoencoder: (N, 3, H, W) in [0, 1] <-> latent (N, latent_dim) in (0, 1).

    Encoder: ``len(channels)`` convolutions (kernel 3, stride 2), fully connected to ``hidden_dim``,
    then to ``latent_dim``. Decoder: fully connected to ``hidden_dim`` and to the last feature map,
    then the deconvolutions back to (3, H, W). Batch norm and ReLU on every layer except the
    latent layer and the output layer, which end in a Sigmoid.
    """

    def __init__(
        self, image_size: tuple[int, int], channels: tuple[int, ...], hidden_dim: int, latent_dim: int
    ) -> None:
        super().__init__()
        sizes = [tuple(image_size)]
        for _ in channels:
            sizes.append((conv_output_size(sizes[-1][0]), conv_output_size(sizes[-1][1])))
        feature_shape = (channels[-1], *sizes[-1])
        feature_dim = channels[-1] * sizes[-1][0] * sizes[-1][1]

        encoder: list[nn.Module] = []
        for c_in, c_out in zip((3, *channels[:-1]), channels, strict=True):
            encoder += [
                nn.Conv2d(c_in, c_out, 3, stride=2, padding=1, bias=False),
                nn.BatchNorm2d(c_out),
                nn.ReLU(),
            ]
        encoder += [
            nn.Flatten(),
            nn.Linear(feature_dim, hidden_dim, bias=False),
            nn.BatchNorm1d(hidden_dim),
            nn.ReLU(),
            nn.Linear(hidden_dim, latent_dim),
            nn.Sigmoid(),
        ]
        self.encoder = nn.Sequential(*encoder)

        decoder: list[nn.Module] = [
            nn.Linear(latent_dim, hidden_dim, bias=False),
            nn.BatchNorm1d(hidden_dim),
            nn.ReLU(),
            nn.Linear(hidden_dim, feature_dim, bias=False),
            nn.BatchNorm1d(feature_dim),
            nn.ReLU(),
            UnflattenChannelsLast(1, feature_shape),
        ]
        # Deconvolution i undoes convolution i; output_padding restores odd/even sizes exactly.
        c_outs = (3, *channels[:-1])
        for i in reversed(range(len(channels))):
            out_h, out_w = sizes[i]
            in_h, in_w = sizes[i + 1]
            padding = (out_h - 2 * in_h + 1, out_w - 2 * in_w + 1)
            last = i == 0
            decoder.append(
                nn.ConvTranspose2d(
                    channels[i], c_outs[i], 3, stride=2, padding=1, output_padding=padding, bias=last
                )
            )
            decoder += [nn.Sigmoid()] if last else [nn.BatchNorm2d(c_outs[i]), nn.ReLU()]
        self.decoder = nn.Sequential(*decoder)

    def encode(self, images: Tensor) -> Tensor:
        """(N, 3, H, W) -> (N, latent_dim)."""
        return self.encoder(images.contiguous(memory_format=torch.channels_last))

    def decode(self, latent: Tensor) -> Tensor:
        """(N, latent_dim) -> (N, 3, H, W)."""
        return self.decoder(latent)


def _tanh_mlp(dims: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for d_in, d_out in zip(dims[:-1], dims[1:], strict=True):
        layers += [nn.Linear(d_in, d_out), nn.Tanh()]
    return nn.Sequential(*layers)


class RNNPBNetwork(nn.Module):
    """Fully connected layers, stacked LSTM, fully connected layers; tanh on every fully connected layer.

    (B, T, input_dim) -> (B, T, output_dim) in (-1, 1), with the LSTM state carried in and out.
    """

    def __init__(
        self,
        input_dim: int,
        output_dim: int,
        input_dims: tuple[int, ...],
        lstm_dim: int,
        lstm_layers: int,
        output_dims: tuple[int, ...],
    ) -> None:
        super().__init__()
        self.input_layers = _tanh_mlp([input_dim, *input_dims])
        self.lstm = nn.LSTM(input_dims[-1], lstm_dim, num_layers=lstm_layers, batch_first=True)
        self.output_layers = _tanh_mlp([lstm_dim, *output_dims, output_dim])

    def forward(self, x: Tensor, state: RecurrentState | None = None) -> tuple[Tensor, RecurrentState]:
        hidden, state = self.lstm(self.input_layers(x), state)
        return self.output_layers(hidden), state


def step_difference_covariance(z: Tensor, valid: Tensor) -> tuple[Tensor, int]:
    """Covariance of the step differences z[:, t+1] - z[:, t] over the pairs where both frames are valid.

    z: (B, T, D); valid: (B, T) bool. Returns (D, D) (unbiased, zeros with fewer than 2 pairs) and
    the number of pairs used.
    """
    pairs = valid[:, 1:] & valid[:, :-1]
    diffs = (z[:, 1:] - z[:, :-1])[pairs]
    n = diffs.shape[0]
    if n < 2:
        return z.new_zeros(z.shape[-1], z.shape[-1]), n
    centred = diffs - diffs.mean(dim=0)
    return centred.T @ centred / (n - 1), n


def covariance_root(covariance: Tensor) -> Tensor:
    """(D, D) R with R R^T = covariance, for a symmetric positive semi-definite (possibly singular) input."""
    eigenvalues, eigenvectors = torch.linalg.eigh(covariance)
    return eigenvectors * eigenvalues.clamp_min(0).sqrt()


class RNNPBPolicy(PreTrainedPolicy):
    """The paper's RNNPB imitation policy, closed loop: each step encodes the camera image to s_t,
    reads u_t from ``observation.state``, and advances the LSTM by one step to predict u_{t+1} .. u_{t+H};
    the executed action is u_{t+1}, or the temporal ensemble of the steps' predictions of it."""

    config_class = RNNPBConfig
    name = "rnnpb"

    def __init__(
        self, config: RNNPBConfig, dataset_meta: LeRobotDatasetMetadata | None = None, **kwargs
    ) -> None:
        """``dataset_meta`` (passed by ``make_policy``) gives the number of training episodes, one
        parametric bias each; without it ``config.num_train_episodes`` must be set (a checkpoint's is)."""
        super().__init__(config)
        config.validate_features()
        if dataset_meta is not None:
            if config.num_train_episodes not in (None, dataset_meta.total_episodes):
                raise ValueError(
                    f"the policy has parametric biases for {config.num_train_episodes} episodes, the dataset "
                    f"has {dataset_meta.total_episodes}: train a new policy for a different dataset"
                )
            config.num_train_episodes = dataset_meta.total_episodes
            longest_episode = max(dataset_meta.episodes["length"])
            if longest_episode > config.sequence_length + 1:
                logging.warning(
                    f"sequence_length={config.sequence_length} is shorter than the longest training episode "
                    f"({longest_episode} frames): prefixes ending after frame {config.sequence_length} do not "
                    f"start at the episode's first frame; set --policy.sequence_length={longest_episode - 1}"
                )
        if config.num_train_episodes is None:
            raise ValueError(
                "num_train_episodes is unknown: build the policy from a dataset (make_policy) "
                "or a checkpoint, or set config.num_train_episodes"
            )
        if (
            config.execution_pb_episode is not None
            and config.execution_pb_episode >= config.num_train_episodes
        ):
            raise ValueError(
                f"execution_pb_episode={config.execution_pb_episode} is not a training episode "
                f"(0..{config.num_train_episodes - 1})"
            )
        self.config = config
        self.state_dim = config.robot_state_feature.shape[0]
        self.action_dim = config.action_feature.shape[0]
        noised_dim = config.latent_dim + self.state_dim

        self.autoencoder = ImageAutoencoder(
            config.image_size, config.conv_channels, config.ae_hidden_dim, config.latent_dim
        )
        output_dim = config.latent_dim + config.action_horizon * self.action_dim  # s_t+1, u_t+1 .. u_t+H
        self.rnn = RNNPBNetwork(
            noised_dim + config.pb_dim,
            output_dim,
            config.rnn_input_dims,
            config.lstm_dim,
            config.lstm_layers,
            config.rnn_output_dims,
        )
        # (num_train_episodes, N_p): p_k of training episode k, zero-initialized.
        self.parametric_bias = nn.Parameter(torch.zeros(config.num_train_episodes, config.pb_dim))
        # Exponential moving averages of the RNN and of the parametric biases over the second stage's
        # updates (``ema_decay``), used at execution, and the number of updates averaged so far.
        self.rnn_average = copy.deepcopy(self.rnn).requires_grad_(False)
        self.register_buffer("parametric_bias_average", torch.zeros_like(self.parametric_bias))
        self.register_buffer("averaged_updates", torch.zeros((), dtype=torch.long))
        # (D, D) moving estimate of Sigma, the covariance of the step differences of z = (s, u), and
        # the number of training batches that have updated it.
        self.register_buffer("noise_covariance", torch.zeros(noised_dim, noised_dim))
        self.register_buffer("noise_covariance_batches", torch.zeros((), dtype=torch.long))
        # Training updates so far: the first ``autoencoder_steps`` are the first stage.
        self.register_buffer("training_updates", torch.zeros((), dtype=torch.long))
        self._recurrent_state: RecurrentState | None = None
        # (dataset frames, N_s) latents of the frozen autoencoder by dataset index, NaN where not
        # computed yet: a frame's latent never changes in the second stage. Not saved.
        self._latent_cache: Tensor | None = None
        self._pending_noise_covariance: Tensor | None = None  # moved by the last forward, kept by update()
        self._temporal_ensembler = (
            None
            if config.temporal_ensemble_coeff is None
            else ACTTemporalEnsembler(config.temporal_ensemble_coeff, config.action_horizon)
        )
        self.reset()

    def train(self, mode: bool = True) -> RNNPBPolicy:
        """Training or eval mode. In eval mode the autoencoder's kernels are stored channels-last like its
        feature maps, so that execution does not re-lay them out at every step (0.1 ms of a 1.7 ms
        ``select_action``, the same results); in training mode contiguous, the layout LeRobot's optimizer
        checkpoint needs."""
        super().train(mode)
        layout = torch.contiguous_format if mode else torch.channels_last
        for kernel in self.autoencoder.parameters():
            if kernel.dim() == 4:
                kernel.data = kernel.data.contiguous(memory_format=layout)
        return self

    def get_optim_params(self) -> list[nn.Parameter]:
        """The trained parameters: the autoencoder, the RNN and the parametric biases (not the averages)."""
        return [p for name, p in self.named_parameters() if not name.startswith("rnn_average.")]

    @torch.no_grad()
    def update(self) -> None:
        """After every optimizer step (lerobot-train calls it): counts the update (which decides the
        stage), keeps the noise covariance the update's batch moved, and moves the weight averages
        towards the current weights. First-stage updates leave the averages alone; the first
        second-stage update copies."""
        self.training_updates += 1
        if self._pending_noise_covariance is not None:
            self.noise_covariance.copy_(self._pending_noise_covariance)
            self.noise_covariance_batches += 1
            self._pending_noise_covariance = None
        if self.config.ema_decay == 0 or self.training_updates <= self.config.autoencoder_steps:
            return
        n = int(self.averaged_updates)
        weight = 1.0 if n == 0 else 1.0 - min(self.config.ema_decay, (1 + n) / (10 + n))
        for average, current in zip(self.rnn_average.parameters(), self.rnn.parameters(), strict=True):
            average.lerp_(current, weight)
        self.parametric_bias_average.lerp_(self.parametric_bias, weight)
        self.averaged_updates += 1

    @property
    def uses_average(self) -> bool:
        """Whether execution runs the weight averages (``ema_decay`` > 0 and at least one update averaged)."""
        return self.config.ema_decay > 0 and bool(self.averaged_updates > 0)

    def reset(self) -> None:
        """Forget the LSTM state and the temporal ensemble; call at every env reset (lerobot-eval does)."""
        self._recurrent_state = None
        if self._temporal_ensembler is not None:
            self._temporal_ensembler.reset()

    @property
    def recurrent_state(self) -> RecurrentState | None:
        """The LSTM (h, c) after the last ``select_action``, each (lstm_layers, B, lstm_dim); None after reset."""
        return self._recurrent_state

    def execution_pb(self) -> Tensor:
        """(N_p,) the parametric bias used by ``select_action``, see ``RNNPBConfig.execution_pb``."""
        if self.config.execution_pb is not None:
            return self.parametric_bias.new_tensor(self.config.execution_pb)
        if self.config.execution_pb_episode is not None:
            table = self.parametric_bias_average if self.uses_average else self.parametric_bias
            return table[self.config.execution_pb_episode].detach()
        return self.parametric_bias.new_zeros(self.config.pb_dim)

    def _resize(self, images: Tensor) -> Tensor:
        """(N, 3, H, W) -> (N, 3, *config.image_size), the autoencoder's input size."""
        if tuple(images.shape[-2:]) == tuple(self.config.image_size):
            return images
        return F.interpolate(
            images, size=tuple(self.config.image_size), mode="bilinear", antialias=True, align_corners=False
        )

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """One closed-loop step: (B, action_horizon, N_u) normalized u_{t+1} .. u_{t+action_horizon} from the
        camera image (B, 3, H, W) and ``observation.state`` (B, N_x). Advances the carried LSTM state."""
        images = batch[self.config.camera_key]
        state = batch[OBS_STATE]
        n = images.shape[0]
        if self._recurrent_state is not None and self._recurrent_state[0].shape[1] != n:
            raise RuntimeError(
                f"batch of {n} after a rollout of {self._recurrent_state[0].shape[1]}: call reset() between episodes"
            )
        latent = self.autoencoder.encode(self._resize(images))
        pb = self.execution_pb().expand(n, -1)
        x = torch.cat([latent, state, pb], dim=-1)[:, None]
        rnn = self.rnn_average if self.uses_average else self.rnn
        prediction, self._recurrent_state = rnn(x, self._recurrent_state)
        return prediction[:, 0, self.config.latent_dim :].reshape(
            n, self.config.action_horizon, self.action_dim
        )

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """(B, N_u) normalized action for the current observation: u_{t+1} of ``predict_action_chunk``, or
        its temporal ensemble (``temporal_ensemble_coeff``)."""
        chunk = self.predict_action_chunk(batch)
        if self._temporal_ensembler is None:
            return chunk[:, 0]
        return self._temporal_ensembler.update(chunk)

    @property
    def trains_autoencoder(self) -> bool:
        """Whether the next training update is of the first stage (the autoencoder alone)."""
        return bool(self.training_updates < self.config.autoencoder_steps)

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """Training loss on episode prefixes: images (B, T+1, 3, H, W), ``observation.state`` (B, T+1, N_x),
        ``action`` (B, T+1, N_u) for frames t-T .. t, ``episode_index`` (B,), and their ``*_is_pad``
        masks. The batch is not modified.

        First stage (the first ``autoencoder_steps`` training updates): the reconstruction loss of a
        random subset of the valid frames. Second stage, and in eval mode: the prediction loss of the
        RNN on the frozen autoencoder's latents; in training mode with input noise from the noise
        covariance moved by this batch, which ``update()`` then keeps. Only the loss is computed here.
        """
        key = self.config.camera_key
        images, state, action = batch[key], batch[OBS_STATE], batch[ACTION]
        frames = self.config.sequence_length + 1
        if images.ndim != 5 or images.shape[1] != frames or action.shape[1] != frames:
            raise ValueError(
                f"forward needs sequences of {frames} observations and actions (the config's delta indices), "
                f"got {key} {tuple(images.shape)} and {ACTION} {tuple(action.shape)}"
            )
        episodes = batch[EPISODE_INDEX].reshape(-1)
        num_episodes = len(self.parametric_bias)
        if episodes.min() < 0 or episodes.max() >= num_episodes:
            raise ValueError(
                f"episode_index outside 0..{num_episodes - 1}: the dataset "
                "is not the one the policy was built for"
            )
        valid = ~(
            batch[f"{key}{PAD_SUFFIX}"] | batch[f"{OBS_STATE}{PAD_SUFFIX}"] | batch[f"{ACTION}{PAD_SUFFIX}"]
        )
        if self.training and self.trains_autoencoder:
            return self._reconstruction_loss(images, valid)

        # Valid frames first, in order: the LSTM starts at the earliest frame of each prefix.
        image_rows = valid.nonzero(as_tuple=True)  # the valid frames, sample by sample, in time order
        order = torch.argsort((~valid).to(torch.uint8), dim=1, stable=True)  # (B, T+1)
        valid = valid.gather(1, order)
        state = state.gather(1, order[..., None].expand_as(state))
        action = action.gather(1, order[..., None].expand_as(action))
        latent = images.new_zeros(*valid.shape, self.config.latent_dim)
        latent[valid] = self._frozen_latents(images, image_rows, valid, batch.get(FRAME_INDEX))

        z = torch.cat([latent, state], dim=-1)  # (B, T+1, D)
        inputs = z  # the RNN's (s_k, u_k), noised in training
        if self.training:
            covariance = self._moved_noise_covariance(z, valid)
            noise = torch.randn_like(inputs) @ covariance_root(covariance).T
            inputs = inputs + self.config.noise_scale * noise
        pb = self.parametric_bias[episodes]  # (B, N_p)
        if self.training and self.config.pb_dropout > 0:
            kept = torch.rand(len(episodes), 1, device=pb.device) >= self.config.pb_dropout
            pb = pb * kept  # dropped sequences run with p = 0, the execution default
        pb = pb[:, None].expand(-1, frames, -1)
        prediction, _ = self.rnn(torch.cat([inputs, pb], dim=-1))  # step k: s_k+1, a_k .. a_k+H-1

        n_s = self.config.latent_dim
        latent_valid = valid[:, 1:] & valid[:, :-1]
        latent_error = ((prediction[:, :-1, :n_s] - latent[:, 1:]) ** 2).sum(-1) * latent_valid
        # Head h at step k predicts a_{k+h}; head 0 is the one executed.
        action_error = action.new_zeros(())
        action_count = valid.new_zeros((), dtype=torch.long)
        for h in range(min(self.config.action_horizon, frames)):
            head = prediction[:, : frames - h, n_s + h * self.action_dim : n_s + (h + 1) * self.action_dim]
            head_valid = valid[:, h:] & valid[:, : frames - h]
            action_error = action_error + (((head - action[:, h:]) ** 2).sum(-1) * head_valid).sum()
            action_count = action_count + head_valid.sum() * self.action_dim
        latent_count = latent_valid.sum() * n_s
        loss = (latent_error.sum() + action_error) / (latent_count + action_count)
        return loss, {
            "prediction_loss": loss.item(),
            "latent_loss": (latent_error.sum() / latent_count.clamp_min(1)).item(),
            "action_loss": (action_error / action_count.clamp_min(1)).item(),
        }

    @torch.no_grad()
    def _frozen_latents(
        self, images: Tensor, image_rows: tuple[Tensor, ...], valid: Tensor, last_index: Tensor | None
    ) -> Tensor:
        """(N, N_s) latents of the N valid frames ``images[image_rows]`` from the frozen autoencoder.

        ``valid`` (B, T+1) is the mask with each prefix's valid frames first; with ``last_index`` (B,),
        the dataset index of each prefix's last frame, latents are cached by dataset index (a prefix's
        valid frames are consecutive frames of one episode) and only frames not seen before are encoded.
        """
        self.autoencoder.eval()
        if last_index is None or self.trains_autoencoder:
            return self.autoencoder.encode(self._resize(images[image_rows]))
        counts = valid.sum(dim=1, keepdim=True)
        positions = torch.arange(valid.shape[1], device=valid.device)
        frame_index = (last_index.reshape(-1, 1) - counts + 1 + positions)[valid]  # (N,)
        size = int(frame_index.max()) + 1
        if self._latent_cache is None or len(self._latent_cache) < size:
            grown = images.new_full((size, self.config.latent_dim), float("nan"))
            if self._latent_cache is not None:
                grown[: len(self._latent_cache)] = self._latent_cache
            self._latent_cache = grown
        missing = self._latent_cache[frame_index, 0].isnan()
        if missing.any():
            rows = (image_rows[0][missing], image_rows[1][missing])
            self._latent_cache[frame_index[missing]] = self.autoencoder.encode(self._resize(images[rows]))
        return self._latent_cache[frame_index]

    def _reconstruction_loss(self, images: Tensor, valid: Tensor) -> tuple[Tensor, dict]:
        """First-stage loss: MSE of the autoencoder on ``reconstruction_frames`` frames drawn from the
        valid (B, T+1) frames of ``images`` (B, T+1, 3, H, W)."""
        self.autoencoder.train()
        sample, frame = valid.nonzero(as_tuple=True)
        chosen = torch.randperm(len(sample), device=images.device)[: self.config.reconstruction_frames]
        frames = self._resize(images[sample[chosen], frame[chosen]])
        loss = F.mse_loss(self.autoencoder.decode(self.autoencoder.encode(frames)), frames)
        return loss, {"reconstruction_loss": loss.item()}

    @torch.no_grad()
    def _moved_noise_covariance(self, z: Tensor, valid: Tensor) -> Tensor:
        """``noise_covariance`` moved towards this batch's step-difference covariance of z (B, T+1, D),
        left for ``update()`` to keep (unchanged when the batch has fewer than 2 step pairs)."""
        covariance, n_pairs = step_difference_covariance(z, valid)
        if n_pairs < 2:
            return self.noise_covariance
        momentum = 1.0 if self.noise_covariance_batches == 0 else self.config.noise_covariance_momentum
        self._pending_noise_covariance = self.noise_covariance.lerp(covariance, momentum)
        return self._pending_noise_covariance
