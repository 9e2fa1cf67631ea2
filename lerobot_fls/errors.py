"""Every exception lerobot_fls raises on purpose, under ``FLSError``; the ``fls`` CLI prints any of them as one line."""


class FLSError(Exception):
    """Base class of every error raised by this package."""


class LayoutError(FLSError, ValueError):
    """A board layout or a reset option names something that does not exist (e.g. an unknown peg)."""


class ActionError(FLSError, ValueError):
    """An action is malformed: wrong shape, NaN or infinite entries."""


class IKError(FLSError):
    """The port-constrained IK could not be set up (a frame is missing, the model is inconsistent)."""


class DatasetError(FLSError, ValueError):
    """A path holds no readable LeRobotDataset (missing, empty, or with broken files)."""


class ConstraintsError(FLSError, ValueError):
    """A constraint set is invalid, or a constraints file cannot be read as one."""


class EnvConfigError(FLSError, ValueError):
    """The env is constructed with invalid options (observation type, render mode, image sizes)."""


class PhaseError(FLSError, ValueError):
    """A transition condition, phase list or phase tracker is set up with invalid values."""


class OperatorError(FLSError, ValueError):
    """An operator is configured or driven with invalid values (a parameter, a feedback force, an action)."""


class CollectionError(FLSError, ValueError):
    """A collection cannot start or resume (bad mode, existing root, dataset of another schema)."""


class JournalError(FLSError):
    """A journal cannot be used: another process holds it, or it is not a collection journal."""


class StatsError(FLSError, ValueError):
    """sigma_ave cannot be computed from these trajectories (too few, malformed, no grasp to align on)."""


class PlotError(FLSError, ValueError):
    """A figure cannot be drawn from these inputs."""


class ShieldError(FLSError, ValueError):
    """The shield cannot be set up (unknown mode; a bad constraints file raises ``ConstraintsError``)."""


class EvaluationError(FLSError):
    """A policy checkpoint is missing or ``lerobot-eval`` failed on it."""


class ValidationError(FLSError):
    """The validator could not be installed or run."""


class SpecError(FLSError, ValueError):
    """The experiment spec is missing, malformed or inconsistent."""


class CellFailed(FLSError):
    """``lerobot-train`` failed on a cell."""
