"""Configuration of the RNNPB policy: an image autoencoder and an LSTM with parametric bias.

The model follows "Robotic Constrained Imitation Learning for the Peg Transfer Task in Fundamentals of
Laparoscopic Surgery", section "Constrained Data Collection and Imitation Learning", part 4):

    (s_{t+1}, u_{t+1}) = f(s_t, u_t, p)

with s_t the autoencoder's latent of the camera image, u_t the control input and p the parametric bias.
In LeRobot terms u_t is ``observation.state`` (the command in force) and the predicted u_{t+1} is
``action`` at frame t, both after min-max normalization to [-1, 1]; s_t lies in (0, 1)^latent_dim.
"""

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamConfig
from lerobot.utils.constants import ACTION, OBS_STATE


@PreTrainedConfig.register_subclass("rnnpb")
@dataclass
class RNNPBConfig(PreTrainedConfig):
    """RNNPB policy (``--policy.type=rnnpb``). Every field can be set as ``--policy.<field>=...``.

    Inputs: one camera (``image_key``) and ``observation.state`` (N_x,); output: ``action`` (N_u,).
    Other inputs (more cameras, ``observation.environment_state``) are accepted and ignored.

    Decisions the paper leaves open, taken here (the measurements behind each are in the
    repository's ``docs/rnnpb_design_notes.md``):

    - Training schedule: the paper's two stages in one ``lerobot-train`` run: ``autoencoder_steps``
      updates of the autoencoder by reconstruction, then the RNN and the parametric biases by
      prediction on the frozen autoencoder's latents (cached per frame). The update count is a
      buffer, so ``--resume`` continues in the right stage.
    - Sequences are episode prefixes (``sequence_length`` frames back, padding masked out of every
      loss), so the LSTM starts from a zero state at the episode's first frame, as after ``reset()``.
    - Parametric bias: one learnable p_k (``pb_dim``) per training episode, zero-initialized, indexed
      by the batch's ``episode_index``. Execution uses p = 0 unless ``execution_pb`` or
      ``execution_pb_episode`` says otherwise; ``pb_dropout`` of the sequences train with p = 0, so
      that p = 0 is the image-conditioned average rather than an untrained input.
    - Each step also predicts the next ``action_horizon`` - 1 actions; execution runs the temporal
      ensemble of the predictions of the current action (``temporal_ensemble_coeff``), which moves on
      where the one-step output has a fixed point above the ring.
    - Execution runs an exponential moving average of the RNN's weights (``ema_decay``).
    - Training noise: N(0, noise_scale^2 Sigma) on the RNN's inputs, Sigma the covariance of the
      step-to-step differences of (s, u) over the data (an EMA over batches, saved with the checkpoint).
    """

    n_obs_steps: int = 1
    """Observations per ``select_action`` call; must be 1 (the LSTM carries the history)."""
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MIN_MAX,
            "ACTION": NormalizationMode.MIN_MAX,
        }
    )
    """Per feature type: images stay in [0, 1] (the decoder's Sigmoid reconstructs them); state and
    action go to [-1, 1], the range of the RNN's tanh output."""

    # Inputs.
    image_key: str | None = None
    """Camera to encode, e.g. ``observation.images.endoscope``; None takes the only camera."""
    image_size: tuple[int, int] = (96, 128)
    """(height, width) in pixels the autoencoder works at (the paper's 128x96); images of another
    size are resized (bilinear, antialiased) before encoding."""

    # Image autoencoder.
    conv_channels: tuple[int, ...] = (8, 16, 32, 64, 128)
    """Output channels of the encoder's convolutions (kernel 3, stride 2, padding 1), one entry per
    convolution (the paper: 5); the decoder's deconvolutions mirror them."""
    ae_hidden_dim: int = 1024
    """Units of the fully connected layer between the convolutions and the latent (both ways)."""
    latent_dim: int = 12
    """N_s, dimension of the image latent s. The latent layer ends the encoder: no batch norm and a
    Sigmoid, like the decoder's output layer; every other layer has batch norm and ReLU."""
    autoencoder_steps: int = 400
    """Training updates of the first stage (the autoencoder alone); the RNN trains after them."""
    reconstruction_frames: int = 256
    """Frames per first-stage update the autoencoder reconstructs, drawn at random from the batch's
    valid frames (a batch of prefixes holds about B x 150)."""

    # RNN with parametric bias.
    rnn_input_dims: tuple[int, ...] = (500, 300, 100)
    """Units of the fully connected layers between the input (N_s + N_x + N_p) and the LSTM."""
    lstm_dim: int = 100
    """Units of each LSTM layer."""
    lstm_layers: int = 2
    """Number of stacked LSTM layers."""
    rnn_output_dims: tuple[int, ...] = (100, 300, 500)
    """Units of the fully connected layers between the LSTM and the output (N_s + H N_u); every fully
    connected layer, the output included, has a tanh."""
    action_horizon: int = 10
    """H, actions each step predicts, u_{t+1} .. u_{t+H} (the output layer has N_s + H N_u units);
    execution ensembles them over steps (``temporal_ensemble_coeff``). The paper: 1; see the class docstring."""
    pb_dim: int = 4
    """N_p, dimension of the parametric bias (the paper does not give it)."""
    num_train_episodes: int | None = None
    """Rows of the parametric-bias table, one per training episode; filled from the dataset's
    ``total_episodes`` when the policy is built and saved with the checkpoint."""
    execution_pb: list[float] | None = None
    """p used at execution (``pb_dim`` values); None: zeros, or see ``execution_pb_episode``."""
    execution_pb_episode: int | None = None
    """Training episode whose learned p is used at execution; exclusive with ``execution_pb``."""
    pb_dropout: float = 0.75
    """Probability that a second-stage training sequence runs with p = 0 instead of its episode's p_k,
    so that p = 0, the execution default, is a trained input: the average of all demonstrations,
    conditioned on the image. 0 trains every sequence with its p_k, as in the paper."""

    # Training.
    sequence_length: int = 400
    """Frames of history per training sample before its last frame (0.1 s each at 10 fps); at least
    the longest training episode minus one, so that every sample starts at the episode's first frame
    (the policy warns when it is shorter). The default covers any episode of the FLS env (400 steps);
    the data loading time of an update grows with it, so fit it to the dataset (``make rnnpb``: 330)."""
    noise_scale: float = 0.3
    """Input noise is N(0, noise_scale^2 Sigma), Sigma the covariance of step differences (paper: 0.3)."""
    noise_covariance_momentum: float = 0.05
    """Weight of each training batch's estimate in the moving average of Sigma; the first batch
    sets Sigma outright."""
    ema_decay: float = 0.995
    """Decay of the exponential moving average of the RNN's weights and the parametric biases over the
    second stage's updates; execution uses the average. The first second-stage update copies the
    weights, update n >= 1 of the stage decays by min(ema_decay, (1 + n) / (10 + n)) (a warm-up, so
    that a short stage is not dominated by its first weights). 0 executes the last update's weights."""
    optimizer_lr: float = 1e-3
    """Adam learning rate (Adam as in the paper, no weight decay, so p_k is not pulled to 0)."""

    # Execution.
    binary_action_indices: tuple[int, ...] = (6, 7)
    """Action dimensions that are open/close commands (the FLS jaws, left and right); after
    unnormalization a value above ``binary_action_threshold`` becomes 1 (closed), any other 0.
    Set ``[]`` for datasets without such dimensions."""
    binary_action_threshold: float = 0.5
    """Threshold for ``binary_action_indices``, in the action's own units (the paper: 0.5)."""
    temporal_ensemble_coeff: float | None = 0.01
    """Execution runs the temporal ensemble of the last ``action_horizon`` steps' predictions of the
    current action (ACT's ``ACTTemporalEnsembler``: weights exp(-coeff * i), i = 0 the oldest
    prediction; 0.01 is ACT's default); None executes u_{t+1} of the current step, as in the paper."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.n_obs_steps != 1:
            raise ValueError(f"n_obs_steps must be 1 (the LSTM carries the history), got {self.n_obs_steps}")
        if len(self.image_size) != 2 or min(self.image_size) <= 0:
            raise ValueError(f"image_size must be (height, width) > 0, got {self.image_size}")
        for name in ("conv_channels", "rnn_input_dims", "rnn_output_dims"):
            dims = getattr(self, name)
            if len(dims) == 0 or min(dims) <= 0:
                raise ValueError(f"{name} must be a non-empty list of positive sizes, got {dims}")
        for name in (
            "ae_hidden_dim",
            "latent_dim",
            "lstm_dim",
            "lstm_layers",
            "pb_dim",
            "sequence_length",
            "reconstruction_frames",
            "action_horizon",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.num_train_episodes is not None and self.num_train_episodes <= 0:
            raise ValueError(f"num_train_episodes must be positive, got {self.num_train_episodes}")
        if self.execution_pb is not None and self.execution_pb_episode is not None:
            raise ValueError("set at most one of execution_pb and execution_pb_episode")
        if self.execution_pb is not None and len(self.execution_pb) != self.pb_dim:
            raise ValueError(f"execution_pb needs pb_dim={self.pb_dim} values, got {len(self.execution_pb)}")
        if self.execution_pb_episode is not None:
            if self.execution_pb_episode < 0:
                raise ValueError(f"execution_pb_episode must be >= 0, got {self.execution_pb_episode}")
            if self.num_train_episodes is not None and self.execution_pb_episode >= self.num_train_episodes:
                raise ValueError(
                    f"execution_pb_episode={self.execution_pb_episode} is not a training episode "
                    f"(0..{self.num_train_episodes - 1})"
                )
        if self.autoencoder_steps < 0 or self.noise_scale < 0:
            raise ValueError("autoencoder_steps and noise_scale must be >= 0")
        if not 0 <= self.ema_decay < 1:
            raise ValueError(f"ema_decay must be in [0, 1), got {self.ema_decay}")
        if not 0 <= self.pb_dropout <= 1:
            raise ValueError(f"pb_dropout is a probability in [0, 1], got {self.pb_dropout}")
        if not 0 < self.noise_covariance_momentum <= 1:
            raise ValueError(
                f"noise_covariance_momentum must be in (0, 1], got {self.noise_covariance_momentum}"
            )
        if self.optimizer_lr <= 0:
            raise ValueError(f"optimizer_lr must be positive, got {self.optimizer_lr}")
        if len(set(self.binary_action_indices)) != len(self.binary_action_indices):
            raise ValueError(f"binary_action_indices has duplicates: {self.binary_action_indices}")
        if any(i < 0 for i in self.binary_action_indices):
            raise ValueError(f"binary_action_indices must be >= 0, got {self.binary_action_indices}")

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(lr=self.optimizer_lr)

    def get_scheduler_preset(self) -> None:
        return None

    def validate_features(self) -> None:
        """Checks the inputs and outputs against the model's needs; raises ValueError naming the fix."""
        cameras = self.image_features
        if self.image_key is None:
            if len(cameras) != 1:
                raise ValueError(
                    f"RNNPB encodes one camera; the inputs have {sorted(cameras) or 'none'}: "
                    "set --policy.image_key to one of them"
                )
        elif self.image_key not in cameras:
            raise ValueError(
                f"image_key {self.image_key!r} is not a camera input; cameras: {sorted(cameras)}"
            )
        if cameras[self.camera_key].shape[0] != 3:
            raise ValueError(f"{self.camera_key} must be RGB (3, H, W), got {cameras[self.camera_key].shape}")
        state = self.robot_state_feature
        if state is None or len(state.shape) != 1:
            raise ValueError(f"RNNPB needs a 1-D {OBS_STATE} input (u_t), got {state}")
        action = self.action_feature
        if action is None or action.type is not FeatureType.ACTION or len(action.shape) != 1:
            raise ValueError(f"RNNPB needs a 1-D {ACTION} output (u_t+1), got {action}")
        out_of_range = [i for i in self.binary_action_indices if i >= action.shape[0]]
        if out_of_range:
            raise ValueError(
                f"binary_action_indices {out_of_range} are out of range for an action of size "
                f"{action.shape[0]}; set --policy.binary_action_indices=[] if it has no open/close dims"
            )

    @property
    def camera_key(self) -> str:
        """The batch key of the camera the autoencoder reads."""
        return self.image_key if self.image_key is not None else next(iter(self.image_features))

    @property
    def observation_delta_indices(self) -> list[int]:
        return list(range(-self.sequence_length, 1))

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(-self.sequence_length, 1))

    @property
    def reward_delta_indices(self) -> None:
        return None
