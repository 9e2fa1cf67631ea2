"""Exceptions raised by lerobot_fls."""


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
