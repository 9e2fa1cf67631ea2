"""``EnvConfig`` for ``--env.type=fls``: builds ``lerobot_fls/PegTransfer-v0`` through ``make_env``."""

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

# Imported for its side effect, the gym registration of lerobot_fls/PegTransfer-v0. make_env
# imports `package_name` only in the calling process; AsyncVectorEnv workers (forkserver) start
# fresh and unpickle this config, which imports this module and so registers the id there too.
import lerobot_fls  # noqa: F401
from lerobot_fls.constants import CAMERA, CONTROL_RATE_HZ, EPISODE_STEPS, IMAGE_SIZE, U_DIM
from lerobot_fls.env import OBS_TYPES
from lerobot_fls.layout import BoardLayout
from lerobot_fls.shield import SHIELD_MODES

ACTION_DIM = U_DIM
"""Tip target xyz left, right (m, board frame), jaw left, right in [0, 1] (>= 0.5 closes)."""
AGENT_POS_DIM = U_DIM
"""Tip targets in force xyz left, right (m, board frame), jaw states in force left, right in {0, 1}."""
ENVIRONMENT_STATE_DIM = 7
"""Object pose: position xyz (m) and orientation quaternion wxyz."""


@EnvConfig.register_subclass("fls")
@dataclass
class FLSEnvConfig(EnvConfig):
    """FLS peg transfer with two port-constrained forceps, seen by an endoscope camera.

    Observation ``pixels/endoscope`` (image_height, image_width, 3) uint8 -> ``observation.images.endoscope``,
    ``agent_pos`` (8,) float32 -> ``observation.state``, and with
    ``obs_type="pixels_agent_pos_environment_state"`` also ``environment_state`` (7,) ->
    ``observation.environment_state``. Action (8,) float32, see ``ACTION_DIM``; ``agent_pos`` has the
    same layout, see ``AGENT_POS_DIM``.
    """

    task: str | None = "PegTransfer-v0"
    """Gym id inside the ``lerobot_fls`` namespace."""
    fps: int = CONTROL_RATE_HZ
    """Control rate (Hz): one env step is 0.1 s of simulated time; fixed by the env."""
    episode_length: int = EPISODE_STEPS
    """Steps before the episode is truncated (40 s at 10 Hz)."""
    obs_type: str = "pixels_agent_pos"
    """``pixels_agent_pos``, or ``pixels_agent_pos_environment_state`` which adds the object pose (7,)
    as ``environment_state``."""
    source_peg: int | None = None
    """Peg the ring starts on in every episode (0, 1, 2 on the default board); None draws it from each
    episode's seed. Evaluating per peg: one ``lerobot-eval`` per value."""
    episode_record_dir: str | None = None
    """Folder where every seeded episode leaves a JSON record (seed, source peg, highest stage, steps,
    largest forceps contact force on the board or a peg); None writes nothing. ``fls evaluate`` sets it."""
    shield_constraints: str | None = None
    """Constraints file (``fls exemplar``) whose per-phase z bands a shield enforces on every command
    the policy sends; None: no shield."""
    shield_mode: str = "hard"
    """With ``shield_constraints``: ``hard`` clamps z into the band, ``soft`` applies the collection's
    feedback law as a virtual fixture, ``none`` only tracks the phase and the safety figures."""
    render_mode: str = "rgb_array"
    """``render()`` returns the eval video frame: the trainer and endoscope views side by side under a label
    strip, (render_height + 20, 2 * render_width, 3) uint8."""
    image_width: int = IMAGE_SIZE[0]
    """Endoscope image width (px)."""
    image_height: int = IMAGE_SIZE[1]
    """Endoscope image height (px)."""
    render_width: int = 320
    """Width of each view in an eval video frame (px)."""
    render_height: int = 240
    """Height of each view in an eval video frame (px)."""
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(AGENT_POS_DIM,)),
        }
    )
    """Env-side features keyed by raw observation name; the camera (and env state) are added in
    ``__post_init__`` so their shapes follow the fields above."""
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            f"pixels/{CAMERA}": f"{OBS_IMAGES}.{CAMERA}",
            "environment_state": OBS_ENV_STATE,
        }
    )
    """Raw feature name -> LeRobot batch key, as ``preprocess_observation`` produces them."""

    def __post_init__(self):
        if self.obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type must be one of {OBS_TYPES}, got {self.obs_type!r}")
        if self.fps != CONTROL_RATE_HZ:
            raise ValueError(f"fps is fixed by the env at {CONTROL_RATE_HZ} Hz, got {self.fps}")
        for name in ("episode_length", "image_width", "image_height", "render_width", "render_height"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.shield_mode not in SHIELD_MODES:
            raise ValueError(f"shield_mode must be one of {SHIELD_MODES}, got {self.shield_mode!r}")
        if self.source_peg is not None:
            BoardLayout.simplified().source_peg(
                self.source_peg
            )  # LayoutError (a ValueError) names the valid values
        self.features[f"pixels/{CAMERA}"] = PolicyFeature(
            type=FeatureType.VISUAL, shape=(self.image_height, self.image_width, 3)
        )
        if self.obs_type == "pixels_agent_pos_environment_state":
            self.features["environment_state"] = PolicyFeature(
                type=FeatureType.ENV, shape=(ENVIRONMENT_STATE_DIM,)
            )
        else:
            self.features.pop("environment_state", None)

    @property
    def package_name(self) -> str:
        """Module whose import registers the gym id."""
        return "lerobot_fls"

    @property
    def gym_kwargs(self) -> dict:
        """Keyword arguments for ``gym.make(self.gym_id, ...)``."""
        return {
            "obs_type": self.obs_type,
            "render_mode": self.render_mode,
            "image_width": self.image_width,
            "image_height": self.image_height,
            "render_width": self.render_width,
            "render_height": self.render_height,
            "source_peg": self.source_peg,
            "episode_record_dir": self.episode_record_dir,
            "shield_constraints": self.shield_constraints,
            "shield_mode": self.shield_mode,
            "max_episode_steps": self.episode_length,
        }
