"""Architecture descriptions: the flat parameter layout a genome decodes into.

A genome file carries its architecture as data (this description), so that a
decoder needs no model zoo: the layers give every tensor's name, shape and
init rule, and `policies` builds the forward pass from the same description.
Layout (``docs/published-genomes.md``): tensors in layer order,
weight then bias, each flattened row-major; conv weights HWIO
``(kh, kw, C_in, C_out)``, dense weights ``(in, out)``; images are NHWC and
flatten in (H, W, C) order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from deepga_cli.errors import DgaArchitectureError

LAYER_KINDS = ("conv", "dense")
PADDINGS = ("same", "valid")
ACTIVATIONS = ("relu", "tanh", "linear")
INIT_RULES = ("scaled", "normc")
OUTPUTS = ("argmax", "continuous")
LAYER_KEYS = {  # the keys a layer of each kind carries in a header: all required, no others
    "dense": {"kind", "units", "act"},
    "conv": {"kind", "units", "act", "kernel", "stride", "padding"},
}
ARCH_KEYS = {"name", "input", "layers", "output", "init", "std_hidden", "std_out"}


@dataclass(frozen=True)
class Layer:
    """One conv or dense layer; a conv stack is flattened before the first dense."""

    kind: str  # "conv" or "dense"
    units: int  # filters of a conv, outputs of a dense layer
    act: str = "relu"  # activation after the layer
    kernel: int = 0  # conv only: square kernel size
    stride: int = 1  # conv only
    padding: str = "valid"  # conv only: "same" (TensorFlow rule) or "valid"

    def to_json(self) -> dict:
        d = {"kind": self.kind, "units": self.units, "act": self.act}
        if self.kind == "conv":
            d.update(kernel=self.kernel, stride=self.stride, padding=self.padding)
        return d


@dataclass(frozen=True)
class TensorSpec:
    """One named tensor of the flat vector: where it lies and how it starts."""

    name: str
    shape: tuple[int, ...]
    offset: int  # index of its first element in the flat vector
    init: str  # "zeros", "scaled" (std / sqrt(fan_in)) or "normc"
    std: float  # std of the init (0 for zeros)

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    @property
    def fan_in(self) -> int:
        return math.prod(self.shape[:-1])


def conv_out(size: int, kernel: int, stride: int, padding: str) -> int:
    """Spatial output size of a conv; "same" is TensorFlow's ``ceil(in / stride)``."""
    if padding == "same":
        return -(-size // stride)
    return (size - kernel) // stride + 1


def same_pads(size: int, kernel: int, stride: int) -> tuple[int, int]:
    """TensorFlow SAME padding (before, after); the extra pixel goes after."""
    out = conv_out(size, kernel, stride, "same")
    total = max((out - 1) * stride + kernel - size, 0)
    return total // 2, total - total // 2


@dataclass(frozen=True)
class Architecture:
    """A feed-forward policy network described as data (JSON in a .dga header)."""

    name: str  # registry name it came from, for people; decode does not use it
    input_shape: tuple[int, ...]  # (H, W, C) for images, (D,) for vectors
    layers: tuple[Layer, ...]
    output: str = "argmax"  # "argmax" (discrete action) or "continuous" (raw outputs)
    init: str = "scaled"  # "scaled" (paper's Xavier variant) or "normc" (Salimans et al.)
    std_hidden: float = 1.0  # init std of hidden layers' weights
    std_out: float = 0.1  # init std of the output layer's weights

    def __post_init__(self):
        _validate(self)

    # --- derived layout -------------------------------------------------
    def tensors(self) -> tuple[TensorSpec, ...]:
        """The flat layout: every tensor's name, shape, offset and init."""
        return _layout(self)

    @property
    def n_params(self) -> int:
        last = self.tensors()[-1]
        return last.offset + last.size

    @property
    def n_outputs(self) -> int:
        return self.layers[-1].units

    def layer_names(self) -> tuple[str, ...]:
        return tuple(t.name.split("/")[0] for t in self.tensors()[::2])

    # --- JSON -----------------------------------------------------------
    def to_json(self) -> dict:
        return {
            "name": self.name,
            "input": list(self.input_shape),
            "layers": [layer.to_json() for layer in self.layers],
            "output": self.output,
            "init": self.init,
            "std_hidden": self.std_hidden,
            "std_out": self.std_out,
        }

    @classmethod
    def from_json(cls, d) -> Architecture:
        """Parse a header's architecture; raises DgaArchitectureError on any defect."""
        try:
            if not isinstance(d, dict) or not isinstance(d["layers"], list):
                raise TypeError("the description and its 'layers' must be an object and a list")
            layers = []
            for i, ld in enumerate(d["layers"]):
                # Every key of its kind, no other (formats/dga.md: no defaults, a new key is a new version).
                keys = LAYER_KEYS.get(ld.get("kind")) if isinstance(ld, dict) else None
                if keys is not None and set(ld) != keys:
                    what = (f"has unknown keys {_short(sorted(set(ld) - keys))}" if set(ld) - keys
                            else f"lacks keys {sorted(keys - set(ld))}")
                    raise DgaArchitectureError(f"architecture layer {i} ({ld['kind']}) {what}; a {ld['kind']} layer"
                                               f" has exactly {sorted(keys)} (rule: no defaults)")
                for key in ("units", "kernel", "stride"):
                    if key in ld and not _is_int(ld[key]):
                        raise TypeError(f"layer {key} must be an integer, got {_short(ld[key])}")
                layers.append(Layer(**ld))
            extra = set(d) - ARCH_KEYS
            if extra:
                raise DgaArchitectureError(f"architecture has unknown keys {_short(sorted(extra))}")
            if ARCH_KEYS - set(d):
                raise DgaArchitectureError(f"architecture lacks keys {sorted(ARCH_KEYS - set(d))}")
            if not isinstance(d["input"], list) or not all(_is_int(x) for x in d["input"]):
                raise TypeError(f"input must be a list of integers, got {_short(d['input'])}")
            for key in ("std_hidden", "std_out"):
                if not _is_number(d[key]):
                    raise TypeError(f"{key} must be a number, got {_short(d[key])}")
            if not isinstance(d["name"], str):
                raise TypeError(f"name must be a string, got {_short(d['name'])}")
            return cls(
                name=d["name"],
                input_shape=tuple(d["input"]),
                layers=tuple(layers),
                output=d["output"],
                init=d["init"],
                std_hidden=float(d["std_hidden"]),
                std_out=float(d["std_out"]),
            )
        except DgaArchitectureError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as e:
            raise DgaArchitectureError(f"architecture description is malformed ({type(e).__name__}: {_short(str(e), 200)})") from None


def _short(x, limit: int = 80) -> str:
    """`repr(x)` cut to `limit` characters, for quoting a bad value in a one-line error."""
    r = repr(x)
    return r if len(r) <= limit else r[: limit - 3] + "..."


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _validate(a: Architecture) -> None:
    def bad(msg):
        raise DgaArchitectureError(f"architecture {_short(a.name)}: {msg}")

    if not a.layers:
        bad("has no layers")
    if len(a.input_shape) not in (1, 3) or any(not isinstance(x, int) or x < 1 for x in a.input_shape):
        bad(f"input shape must be (H, W, C) or (D,) of positive ints, got {_short(a.input_shape)}")
    if a.output not in OUTPUTS:
        bad(f"output must be one of {OUTPUTS}, got {_short(a.output)}")
    if a.init not in INIT_RULES:
        bad(f"init must be one of {INIT_RULES}, got {_short(a.init)}")
    if not (math.isfinite(a.std_hidden) and math.isfinite(a.std_out)) or a.std_hidden < 0 or a.std_out < 0:
        bad("init stds must be finite and >= 0")
    seen_dense = False
    for i, layer in enumerate(a.layers):
        if layer.kind not in LAYER_KINDS:
            bad(f"layer {i} kind must be one of {LAYER_KINDS}, got {_short(layer.kind)}")
        if not isinstance(layer.units, int) or not 1 <= layer.units <= 1 << 20:
            bad(f"layer {i} units must be an int in [1, 2^20], got {_short(layer.units)}")
        if layer.act not in ACTIVATIONS:
            bad(f"layer {i} activation must be one of {ACTIVATIONS}, got {_short(layer.act)}")
        if layer.kind == "conv":
            if seen_dense or len(a.input_shape) != 3:
                bad(f"layer {i}: a conv layer must follow the image input or another conv")
            if layer.padding not in PADDINGS:
                bad(f"layer {i} padding must be one of {PADDINGS}, got {_short(layer.padding)}")
            if not (isinstance(layer.kernel, int) and isinstance(layer.stride, int)) or not (
                1 <= layer.kernel <= 64 and 1 <= layer.stride <= 64
            ):
                bad(f"layer {i} kernel and stride must be ints in [1, 64]")
        else:
            seen_dense = True
    if a.layers[-1].kind != "dense":
        bad("the last layer must be dense")
    h, w = a.input_shape[0], a.input_shape[1] if len(a.input_shape) == 3 else 1
    for i, layer in enumerate(a.layers):
        if layer.kind == "conv":
            h = conv_out(h, layer.kernel, layer.stride, layer.padding)
            w = conv_out(w, layer.kernel, layer.stride, layer.padding)
            if h < 1 or w < 1:
                bad(f"layer {i} leaves no pixels ({h}x{w}); use a smaller kernel or 'same' padding")
    total = sum(t.size for t in _layout(a))
    if total > 1 << 31:
        bad(f"has {total} parameters, more than 2^31")


def _layout(a: Architecture) -> tuple[TensorSpec, ...]:
    n_conv = sum(layer.kind == "conv" for layer in a.layers)
    n_dense = len(a.layers) - n_conv
    specs, offset, conv_i, dense_i = [], 0, 0, 0
    if len(a.input_shape) == 3:
        h, w, c = a.input_shape
    else:
        h = w = None
        c = a.input_shape[0]
    flat = None
    for idx, layer in enumerate(a.layers):
        last = idx == len(a.layers) - 1
        if layer.kind == "conv":
            conv_i += 1
            name = f"conv{conv_i}"
            wshape = (layer.kernel, layer.kernel, c, layer.units)
            h = conv_out(h, layer.kernel, layer.stride, layer.padding)
            w = conv_out(w, layer.kernel, layer.stride, layer.padding)
            c = layer.units
        else:
            dense_i += 1
            if flat is None:
                flat = (h * w * c) if h is not None else c
            else:
                flat = c
            if last:
                name = "out"
            elif n_dense == 2:
                name = "fc"
            else:
                name = f"fc{dense_i}"
            wshape = (flat, layer.units)
            c = layer.units
        std = a.std_out if last else a.std_hidden
        wspec = TensorSpec(f"{name}/w", wshape, offset, a.init, std)
        offset += wspec.size
        bspec = TensorSpec(f"{name}/b", (layer.units,), offset, "zeros", 0.0)
        offset += bspec.size
        specs += [wspec, bspec]
    return tuple(specs)
