"""Typed errors of deepga: raised by the library, printed once by the CLI.

Every message names the input, the rule it breaks, the actual value and the
fix, so that the CLI can print ``str(error)`` as one line.  This module is a
leaf: every layer may import it and it imports nothing of deepga.
"""


class DeepgaError(Exception):
    """Base of every error deepga raises on purpose; the CLI exits with `exit_code`."""

    exit_code = 1


class ConfigError(DeepgaError):
    """An impossible or inconsistent option or hyperparameter (bad usage)."""

    exit_code = 2


class UnknownNameError(ConfigError):
    """A name (environment, architecture, strategy) that no registry knows."""


class DependencyMissingError(DeepgaError):
    """An optional dependency is not installed; the message names the pip extra."""


class NoiseTableError(DeepgaError):
    """A cached noise table is missing, truncated, altered or not the one asked for."""


class NoiseTableMismatchError(NoiseTableError):
    """A genome names a noise table other than the one supplied."""


class NoiseTableDamagedError(NoiseTableError):
    """Table bytes do not match the block digests recorded when the table was built."""


class NoiseTableTooLargeError(NoiseTableError):
    """A genome names a table larger than deepga builds without being asked (--max-table-gb)."""


class NonFiniteWeightsError(DeepgaError):
    """Decoding a genome gives an inf or NaN weight (its sigmas overflow float32)."""


class RunFolderError(DeepgaError):
    """A run folder that cannot be created, resumed or written."""


class CheckpointWriteError(RunFolderError):
    """Writing a checkpoint failed (full disk, no permission); the previous one is intact."""


class EnvError(DeepgaError):
    """An environment that cannot be built or run as asked."""


class ClusterError(DeepgaError):
    """A Ray cluster that cannot be reached, refuses the connection or keeps losing its workers."""


class WeightsFileError(DeepgaError):
    """An HDF5 weights file that is not a deepga export, is damaged, or fails its checksum."""


class WeightsOutsideFileError(WeightsFileError):
    """An HDF5 file that would make the reader open other files (links, virtual or external storage)."""


class WeightsLayoutError(WeightsFileError):
    """An HDF5 attribute or dataset of the wrong kind, type or shape for the file's architecture."""


class WeightsChecksumError(WeightsFileError):
    """HDF5 weights that do not hash to their params_sha256, or are not finite."""


class SeedListError(DeepgaError):
    """A published seed list (the paper authors' JSON genome) that is not well formed."""


# --- .dga reader errors: one class per way a file can be wrong (formats/dga.md) ---


class DgaError(DeepgaError):
    """Base of the .dga reader's errors; `path` names the file when known."""

    def __init__(self, message: str, path: str | None = None):
        self.path = path
        super().__init__(f"{path}: {message}" if path else message)


class DgaBadMagicError(DgaError):
    """The file does not start with the .dga magic bytes."""


class DgaUnsupportedVersionError(DgaError):
    """The format version is not one this deepga reads."""


class DgaUnknownKindError(DgaError):
    """The container kind is neither genome nor population."""


class DgaBadFlagsError(DgaError):
    """Reserved flag bits or reserved bytes are set."""


class DgaTruncatedError(DgaError):
    """The file ends before the lengths its preamble and header declare."""


class DgaTrailingBytesError(DgaError):
    """The file has bytes after its checksum."""


class DgaChecksumError(DgaError):
    """The SHA-256 trailer does not match the file's bytes."""


class DgaHeaderTooLargeError(DgaError):
    """The declared header length exceeds the format's cap."""


class DgaHeaderError(DgaError):
    """The header is not valid (deflate, UTF-8, JSON or schema)."""


class DgaBodyError(DgaError):
    """The body does not match the arrays the header declares."""


class DgaSeedRangeError(DgaError):
    """A seed (table offset) does not fit the noise table the genome names."""


class DgaArchitectureError(DgaError):
    """The architecture description is unknown or inconsistent."""

