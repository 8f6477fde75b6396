"""mocapkit: labeling and gap filling of optical motion capture."""

__version__ = "0.1.0"

from mocapkit.errors import InputFileError, MocapkitError  # noqa: E402
from mocapkit.trial import PointCloudSequence, Trial  # noqa: E402

__all__ = ["InputFileError", "MocapkitError", "PointCloudSequence", "Trial", "__version__"]
