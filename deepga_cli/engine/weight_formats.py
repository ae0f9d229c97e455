"""Weights formats `deepga decode -o` writes, picked by the file's suffix (no torch import: the CLI's help uses it)."""

from __future__ import annotations

from pathlib import Path

from deepga_cli.errors import ConfigError

ONNX_OPSET = 17  # onnxruntime >= 1.14 and current ONNX tools run it; the graph uses Pad, Clip, ArgMax
# Output formats by file suffix; `deepga decode -o` picks one from its name.
SUFFIXES = {".h5": "h5", ".hdf5": "h5", ".npz": "npz", ".onnx": "onnx", ".pt": "pt"}
FORMATS = ("h5", "npz", "onnx", "pt")


def format_for(path, fmt: str | None = None) -> str:
    """The format to write `path` in: `fmt` if given, else its suffix's; ConfigError for an unknown suffix."""
    if fmt is not None:
        if fmt not in FORMATS:
            raise ConfigError(f"--format {fmt!r} is not a weights format; choose one of {', '.join(FORMATS)}")
        return fmt
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        what = f"suffix {suffix!r}" if suffix else "no suffix"
        raise ConfigError(f"-o {path}: {what} names no weights format; name the file .h5 (HDF5), .npz (numpy),"
                          " .onnx (ONNX) or .pt (torch state_dict), or give --format")
    return SUFFIXES[suffix]
