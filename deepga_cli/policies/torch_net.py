"""Forward passes of genome networks: many individuals, each with its own weights.

The Deep GA (Such et al. 2018, Sec. 3.1) evaluates a population whose every
member has different weights, and gets its single-desktop speed from batching
those forward passes (Sec. 3.1, "GAs can also use GPUs to speed up the forward
pass"). `BatchedPolicy` runs K individuals at once, each on its own M
observations, straight from their flat weight vectors (layout in
`deepga_cli.genome.arch`): every tensor is a view of the flat vector, nothing is
copied or reordered. Networks are those of Sec. 4.1 (the 4M-parameter Atari
net, TensorFlow SAME padding) and SI "Humanoid Locomotion" (2 x 256 tanh MLP).

How (fastest exact way measured on 2 CPU cores, see ``benchmarks/forward.py``):
activations stay NHWC throughout, so a conv is an im2col by `as_strided` whose
patch order (kh, kw, C_in) matches the HWIO weight's row-major layout, and one
``baddbmm`` per layer multiplies every individual's patches by its own weight
view; the conv output is already NHWC, so the (H, W, C) flatten is free, and the
7744 x 512 dense weight is used in place, by one of two kernels the caller picks
(`forward`'s `vector`: a matrix-vector product per observation, or one matrix
product of an individual's observations). On a CPU the vector kernel of a big
ReLU-fed dense layer reads only the weight rows of the non-zero inputs, about
half of them (`nonzero_sums`). `module_from_flat` builds the same network as
an ordinary `torch.nn.Module` for one genome.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from deepga_cli.errors import ConfigError
from deepga_cli.genome.arch import Architecture, conv_out, same_pads

_SHARED_ROWS: dict[tuple, tuple[int, int]] = {}  # BatchedPolicy.shared_rows: key -> (result, limit checked)
_BATCH_SAME: dict[tuple, bool] = {}  # products: operands' layout and threads -> the batched call gives each item its bits alone
_CHECK_FLOATS = 1 << 21  # products whose operands hold more are not checked: one call each on a CPU, batched on a GPU
ACTIVATIONS = {"relu": torch.relu_, "tanh": torch.tanh_, "linear": lambda x: x}  # in place: our buffers
# The same activations written into `out` (a view: the inside of a padded input), the same bits as in place.
_ACTIVATIONS_INTO = {"relu": lambda x, out: torch.clamp_min(x, 0.0, out=out), "tanh": lambda x, out: torch.tanh(x, out=out),
                     "linear": lambda x, out: out.copy_(x)}
_PADDED = threading.local()  # per thread: zero-bordered conv inputs by shape, whose border nothing writes
_PADDED_KEEP_BYTES = 64 * 2**20  # kept per thread, at most (K x M varies with what is in play)
_MODULE_ACTS = {"relu": torch.relu, "tanh": torch.tanh, "linear": lambda x: x}  # autograd-safe
# A ReLU-fed dense layer with at least this many weights takes `nonzero_sums` in the vector kernel on a CPU: the
# 7744 x 512 (atari-large) and 3136 x 512 (nature-dqn) layers; below, the weights stay in the caches and the
# per-individual call costs more than the weight rows skipped. Part of the kernel's definition: changing it changes results.
NONZERO_MIN_WEIGHTS = 1 << 20
_FIRST_BAG = torch.zeros(1, dtype=torch.int64)  # embedding_bag offsets of a single bag


@dataclass(frozen=True)
class _Step:
    """One layer, resolved: where its tensors lie and the shapes it maps between."""

    kind: str  # "conv" or "dense"
    act: str
    w_off: int  # offset of the weight in the flat vector
    w_shape: tuple[int, ...]  # HWIO for a conv, (in, out) for a dense layer
    w_size: int
    b_off: int
    units: int
    kernel: int = 0
    stride: int = 1
    pads: tuple[int, int, int, int] = (0, 0, 0, 0)  # conv: (top, bottom, left, right)
    out_hw: tuple[int, int] = (0, 0)  # conv: output (H, W)
    nonzero: bool = False  # dense: the vector kernel sums the weight rows of the non-zero inputs (`nonzero_sums`)


def _plan(arch: Architecture, cpu: bool = True) -> tuple[_Step, ...]:
    """Resolve each layer's weight views, padding and output size (`cpu`: whether big ReLU-fed dense layers
    take `nonzero_sums` in the vector kernel; a GPU keeps the products)."""
    specs = arch.tensors()
    steps = []
    hw = arch.input_shape[:2] if len(arch.input_shape) == 3 else None
    for i, layer in enumerate(arch.layers):
        w, b = specs[2 * i], specs[2 * i + 1]
        if layer.kind == "conv":
            k, s = layer.kernel, layer.stride
            h, wd = hw
            if layer.padding == "same":
                pads = same_pads(h, k, s) + same_pads(wd, k, s)
            else:
                pads = (0, 0, 0, 0)
            hw = (conv_out(h, k, s, layer.padding), conv_out(wd, k, s, layer.padding))
            steps.append(_Step("conv", layer.act, w.offset, w.shape, w.size, b.offset, layer.units, k, s, pads, hw))
        else:
            relu_fed = i > 0 and arch.layers[i - 1].act == "relu"
            steps.append(_Step("dense", layer.act, w.offset, w.shape, w.size, b.offset, layer.units,
                               nonzero=cpu and relu_fed and w.size >= NONZERO_MIN_WEIGHTS))
    return tuple(steps)


def scale_uint8(t: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
    """uint8 pixels as float32 in [0, 1]; the one definition, so frames scaled before or inside the net agree bit for bit.

    `out`, if given, is a float32 tensor (a view may do) of `t`'s shape that receives the result."""
    if out is None:
        return t.to(torch.float32).div_(255.0)  # division, not * (1/255): the exact quotient
    return out.copy_(t).div_(255.0)  # the same conversion and the same division, in place


def obs_to_input(obs, device="cpu") -> torch.Tensor:
    """Observations as the network takes them: uint8 images become float32 in [0, 1].

    Args:
        obs: a numpy array or tensor; uint8 (an image from the environment) is
            divided by 255 on `device`, floats are cast to float32.
        device: where the result lives (the uint8 array travels, 4x smaller).

    Returns:
        A float32 tensor of the same shape on `device`.
    """
    t = torch.as_tensor(obs).to(device)
    if t.dtype == torch.uint8:
        return scale_uint8(t)
    if not t.dtype.is_floating_point:
        raise ConfigError(f"observations must be uint8 images or floats, got {t.dtype}; scale them to [0, 1] first")
    return t.to(torch.float32)


class BatchedPolicy:
    """K individuals' forward passes at once, each with its own flat weight vector.

    Args:
        arch: the network; weights follow ``arch.tensors()`` exactly.
        device: torch device the weights and observations are on.

    Example:
        >>> policy = BatchedPolicy(atari_large())
        >>> w = torch.zeros(8, policy.n_params)        # 8 individuals
        >>> x = obs_to_input(np.zeros((8, 1, 84, 84, 4), np.uint8))
        >>> policy.act(w, x).shape                     # one action per observation
        torch.Size([8, 1])
    """

    def __init__(self, arch: Architecture, device="cpu"):
        self.arch = arch
        self.device = torch.device(device)
        self.n_params = arch.n_params
        self.n_outputs = arch.n_outputs
        self._steps = _plan(arch, cpu=self.device.type == "cpu")
        self.takes_images = self._steps[0].kind == "conv"  # uint8 frames may go in unscaled (see `forward`)
        self._key = (repr(arch), str(self.device))  # the exactness checks' cache key, but for threads and shape

    def __repr__(self) -> str:
        return f"BatchedPolicy({self.arch.name!r}, {self.n_params} params, device={str(self.device)!r})"

    def _check(self, weights, obs) -> tuple[torch.Tensor, torch.Tensor]:
        """Validate shapes and dtypes; returns tensors on this policy's device."""
        weights = torch.as_tensor(weights, device=self.device)
        if not isinstance(obs, torch.Tensor):
            obs = torch.as_tensor(obs)
        if weights.dtype != torch.float32 or weights.dim() != 2 or weights.shape[1] != self.n_params:
            raise ConfigError(
                f"weights for {self.arch.name!r} must be float32 of shape (K, {self.n_params}), "
                f"got {weights.dtype} {tuple(weights.shape)}"
            )
        want = tuple(self.arch.input_shape)
        dtype_ok = obs.dtype == torch.float32 or (self.takes_images and obs.dtype == torch.uint8)
        if not dtype_ok or obs.dim() != 2 + len(want) or tuple(obs.shape[2:]) != want:
            kinds = "float32 or uint8 images" if self.takes_images else "float32"
            hint = " (scale them with obs_to_input first)" if obs.dtype == torch.uint8 else ""
            raise ConfigError(
                f"observations for {self.arch.name!r} must be {kinds} of shape (K, M, {', '.join(map(str, want))}), "
                f"got {obs.dtype} {tuple(obs.shape)}{hint}"
            )
        if obs.shape[0] != weights.shape[0]:
            raise ConfigError(f"{weights.shape[0]} weight vectors but observations for {obs.shape[0]} individuals")
        if weights.stride(1) != 1:
            weights = weights.contiguous()
        return weights, obs.to(self.device)

    @torch.no_grad()
    def forward(self, weights, obs, vector: bool = False) -> torch.Tensor:
        """Outputs of each individual on its own observations.

        Args:
            weights: float32 (K, n_params), row k the flat vector of individual k.
            obs: float32 (K, M, *arch.input_shape); images NHWC in [0, 1], or
                the uint8 images themselves, taken as `obs_to_input` would
                scale them (same bits; the first conv scales them itself,
                so the worker moves uint8 frames, 4x less data).
            vector: the dense layers' kernel (docs/design.md, invariant 2). False: one matrix product of each
                individual's observations (at least two rows), so several episodes of one genome read its
                weights once; True: one matrix-vector product per observation, the fastest way to play a
                genome's only episode (the matrix product of two rows reads the weights as slowly as it
                packs them on some CPUs), but on a CPU a big ReLU-fed dense layer (`_Step.nonzero`) sums
                the weight rows of the observation's non-zero inputs (`nonzero_sums`). The two give
                different last bits; each gives an observation the same bits whatever else is in the call.

        Returns:
            float32 (K, M, n_outputs): row [k, m] is individual k on observation m.
        """
        weights, x = self._check(weights, obs)
        K, M = x.shape[:2]
        if K * M == 0:
            return x.new_zeros(K, M, self.n_outputs, dtype=torch.float32)
        return self._forward(weights, x, vector=vector)

    def _forward(self, weights: torch.Tensor, x: torch.Tensor, start: int = 0, vector: bool = False) -> torch.Tensor:
        """Layers `start` on; x (K, M, ...) is their input (the observations when `start` is 0)."""
        K, M = x.shape[:2]
        x = x.reshape(K * M, *x.shape[2:])
        rows = M  # observations per individual in the dense layers
        act = None  # a conv's activation, applied as the next layer reads its output (into its padding)
        for step in self._steps[start:]:
            w = weights[:, step.w_off : step.w_off + step.w_size]
            b = weights[:, step.b_off : step.b_off + step.units].unsqueeze(1)  # (K, 1, out)
            if step.kind == "conv":
                x, act = conv_layer(x, w, b, step, K, before=act), step.act
                continue
            if act is not None:
                x, act = ACTIVATIONS[act](x), None
            if vector:
                # Each row its own sum (big ReLU-fed layers on a CPU), else one row per matrix: torch's
                # matrix-vector path. Either way a row's bits depend on that row alone.
                x, wk = x.reshape(K, rows, -1), w.view(K, *step.w_shape)
                if step.nonzero:
                    x = nonzero_sums(b, x, wk)
                elif rows == 1:
                    x = products(b, x, wk)
                else:  # observations of one individual: one product each
                    x = torch.cat([products(b, x[:, j : j + 1], wk) for j in range(rows)], 1)
            else:
                x = x.reshape(K, rows, -1)
                if rows == 1:
                    # One row per matrix takes torch's matrix-vector path: other bits than the same row among
                    # several. Two rows (a copy) cost the same weight read and make every observation's
                    # outputs independent of how many observations of its individual share the call.
                    rows, x = 2, x.expand(K, 2, x.shape[2]).contiguous()
                x = products(b, x, w.view(K, *step.w_shape))
            x = ACTIVATIONS[step.act](x)
        if act is not None:  # a net ending in a conv
            x = ACTIVATIONS[act](x)
        return x[:, :M].reshape(K, M, self.n_outputs)

    __call__ = forward

    def shared_rows(self, limit: int) -> int:
        """The most observations per individual (<= `limit`) whose outputs match those of one observation alone.

        Playing several episodes of one individual in one forward reads its
        weights once for all of them (the dense layers' weight stream is the
        wall of a CPU forward), but only if each observation gets the same
        bits as it would alone (docs/design.md, invariant 2). Which GEMM kernel
        torch picks depends on the shapes, the threads and the device, so this
        is checked, not assumed: random weights and inputs, every M in
        2..limit against M = 1, with the current thread count; cached per
        architecture, device and thread count. Returns 1 when even M = 2 differs.
        """
        key = self._key + (torch.get_num_threads(),)
        known = _SHARED_ROWS.get(key)
        if known is not None and (known[1] >= limit or known[0] < known[1]):  # checked that far, or failed earlier
            return min(known[0], limit)
        gen = torch.Generator().manual_seed(0)
        w = (torch.randn(2, self.n_params, generator=gen) * 0.05).to(self.device)
        x = torch.rand(2, limit, *self.arch.input_shape, generator=gen).to(self.device)
        with torch.inference_mode():
            alone = torch.cat([self.forward(w, x[:, m : m + 1]) for m in range(limit)], 1)
            good = 1
            for m in range(2, limit + 1):
                if not torch.equal(self.forward(w, x[:, :m]), alone[:, :m]):
                    break
                good = m
        _SHARED_ROWS[key] = (good, limit)
        return good

    def act(self, weights, obs, **options) -> torch.Tensor:
        """Actions: int64 (K, M) argmax (ties to the lowest index), or the raw float32 (K, M, n_outputs).

        `options` go to `forward` (a `BackgroundPolicy` takes its foreground and base there)."""
        out = self.forward(weights, obs, **options)
        if self.arch.output == "argmax":
            return torch.argmax(out, dim=-1)  # torch returns the first maximal index
        return out


def conv_layer(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor, step: _Step, K: int,
               before: str | None = None) -> torch.Tensor:
    """One conv for K individuals: NHWC (K*M, H, W, C) -> (K*M, Ho, Wo, O) pre-activations, by im2col and baddbmm.

    `before`: the previous layer's activation, applied to `x` as it is read (x is then that layer's output,
    ours to change). Raw uint8 images are scaled as `obs_to_input` scales them (the same bits), before
    the patches, which repeat a pixel (k/s)^2 times: 4x fewer divisions for 8x8/4. A padded input is
    written, scaled or activated, into the inside of a zero-bordered buffer kept per thread and shape
    (on a CPU), so scaling or activating and padding are one pass and the border is never written again.
    """
    k, s = step.kernel, step.stride
    top, bottom, left, right = step.pads
    n, h, wd, c = x.shape
    if step.pads != (0, 0, 0, 0):  # explicit, so SAME may be asymmetric
        padded = _padded((n, h + top + bottom, wd + left + right, c), x.device)
        inside = padded[:, top : top + h, left : left + wd]
        if x.dtype == torch.uint8:
            scale_uint8(x, out=inside)
        elif before is not None:
            _ACTIVATIONS_INTO[before](x, inside)
        else:
            inside.copy_(x)
        x = padded
    elif x.dtype == torch.uint8:
        x = scale_uint8(x).contiguous()
    else:
        x = (x if before is None else ACTIVATIONS[before](x)).contiguous()
    ho, wo = step.out_hw
    sn, sh, sw, _ = x.stride()  # contiguous NHWC: sw == c, so a patch row's (kw, C) is one contiguous run
    patches = x.as_strided((n, ho, wo, k, k * c), (sn, sh * s, sw * s, sh, 1))
    patches = patches.reshape(K, (n // K) * ho * wo, k * k * c)  # the one copy: im2col
    y = products(b, patches, w.view(K, k * k * c, step.units))
    return y.view(n, ho, wo, step.units)


def products(b: torch.Tensor, x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """``b + x @ w`` for each of K individuals, (K, 1, o), (K, r, n), (K, n, o) -> (K, r, o), each with the bits of
    its own product made alone, whatever else is in the call (docs/design.md, invariant 2).

    One batched call where it gives every item those bits, else one call per individual: a BLAS may treat
    the items of a batch differently by their place in it (MKL's AVX2 path on an AMD EPYC does so for
    small products, 512 x 18 or 256 x 17 with one row: every second item gets other last bits). Which it
    is depends on the BLAS, the CPU, the operands' shapes and strides and the threads, so it is checked,
    not assumed, once per such key (`_batch_same`). Products of large operands are not checked (the check
    would hold K random copies of them): on a CPU they are made one by one, each call then costing far more
    than the per-call overhead the batch saves; on a GPU, whose speed is the batched call, they stay batched.
    """
    if x.shape[0] == 1 or _batch_same(b, x, w):
        return torch.baddbmm(b, x, w)
    return _one_by_one(b, x, w)


def nonzero_sums(b: torch.Tensor, x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """``b + x @ w`` for each of K individuals, (K, 1, o), (K, r, n), (K, n, o) -> (K, r, o), reading only the
    weight rows of the non-zero inputs: the vector kernel of a big ReLU-fed dense layer on a CPU.

    Each output row is its own sum (a bag of ``F.embedding_bag``): the weight rows of that row's non-zero
    inputs, each times its input, accumulated in input order from zero, then the bias added. A zero input
    adds nothing to such a sum, so skipping it is exact; after a ReLU about half the inputs are zero, and
    the layer reads half its weights (the 16 MB of atari-large's 7744 x 512 layer are a forward's wall).
    A row's bits depend on that row and its individual's weights alone, whatever else is in the call.
    """
    K, r, n = x.shape
    sums = []
    for k in range(K):
        flat = x[k].reshape(-1).numpy()  # numpy finds the non-zeros faster than torch.nonzero (3-6% of a step)
        at = np.flatnonzero(flat)  # ascending: row by row, each row's inputs in order
        if r == 1:
            offsets, inputs = _FIRST_BAG, at
        else:
            offsets, inputs = torch.from_numpy(np.searchsorted(at, np.arange(0, r * n, n))), at % n
        sums.append(F.embedding_bag(torch.from_numpy(inputs), w[k], offsets, mode="sum",
                                    per_sample_weights=torch.from_numpy(flat[at])).add_(b[k]))
    return sums[0][None] if K == 1 else torch.stack(sums)


def _one_by_one(b: torch.Tensor, x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """`products` made one individual at a time: each item's own call."""
    return torch.cat([torch.baddbmm(b[k : k + 1], x[k : k + 1], w[k : k + 1]) for k in range(x.shape[0])])


def _batch_same(b: torch.Tensor, x: torch.Tensor, w: torch.Tensor) -> bool:
    """Whether one batched `baddbmm` of operands laid out as these gives each item the bits of its own call:
    random data in the same shapes and strides, checked once per layout, device and thread count."""
    key = (x.device.type, torch.get_num_threads()) + tuple((t.shape, t.stride()) for t in (b, x, w))
    ok = _BATCH_SAME.get(key)
    if ok is None:
        if sum(t.numel() for t in (b, x, w)) > _CHECK_FLOATS:
            ok = x.device.type != "cpu"
        else:
            gen = torch.Generator().manual_seed(4)
            b2, x2, w2 = (_random_like(t, gen) for t in (b, x, w))
            with torch.inference_mode():
                ok = torch.equal(torch.baddbmm(b2, x2, w2), _one_by_one(b2, x2, w2))
        _BATCH_SAME[key] = ok
    return ok


def _random_like(t: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """Random floats in `t`'s shape and strides (a weight view's rows lie n_params apart: only its own
    elements are written, so the rest of the span costs address space, not memory; a broadcast dimension,
    stride 0, repeats its one entry as in `t`)."""
    span = 1 + sum((size - 1) * stride for size, stride in zip(t.shape, t.stride()))
    base = torch.empty(span, dtype=t.dtype, device=t.device)
    distinct = [size if stride else 1 for size, stride in zip(t.shape, t.stride())]
    base.as_strided(distinct, t.stride()).copy_(torch.rand(distinct, generator=gen) - 0.5)
    return base.as_strided(t.shape, t.stride())


def _padded(shape: tuple[int, ...], device: torch.device) -> torch.Tensor:
    """A float32 tensor of `shape` whose border (what a conv's input does not fill) is zero: one kept per
    thread and shape on a CPU (callers write only its inside), a fresh one elsewhere."""
    if device.type != "cpu":
        return torch.zeros(shape, dtype=torch.float32, device=device)
    kept = getattr(_PADDED, "buffers", None)
    if kept is None:
        kept = _PADDED.buffers = {}
    buffer = kept.get(shape)
    if buffer is None:
        if 4 * (sum(b.numel() for b in kept.values()) + np.prod(shape)) > _PADDED_KEEP_BYTES:
            kept.clear()
        with torch.inference_mode(False):  # a normal tensor: written in place in and outside inference mode
            buffer = kept[shape] = torch.zeros(shape, dtype=torch.float32)
    return buffer


class _Net(nn.Module):
    """One network as ordinary torch layers; NHWC float input, (B, n_outputs) output."""

    def __init__(self, arch: Architecture):
        super().__init__()
        self.arch = arch
        self.steps = _plan(arch)
        self.layers = nn.ModuleDict()
        names = arch.layer_names()
        for name, step in zip(names, self.steps):
            if step.kind == "conv":
                kh, kw, c_in, c_out = step.w_shape
                self.layers[name] = nn.Conv2d(c_in, c_out, (kh, kw), stride=step.stride)
            else:
                self.layers[name] = nn.Linear(*step.w_shape)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        conv = len(self.arch.input_shape) == 3
        if conv:
            x = x.permute(0, 3, 1, 2)  # NHWC -> NCHW for nn.Conv2d
        for layer, step in zip(self.layers.values(), self.steps):
            if step.kind == "conv":
                top, bottom, left, right = step.pads
                x = layer(F.pad(x, (left, right, top, bottom)))
            else:
                if conv:  # flatten in (H, W, C) order, as the genome's dense weight expects
                    x, conv = x.permute(0, 2, 3, 1).flatten(1), False
                x = layer(x)
            x = _MODULE_ACTS[step.act](x)
        return x


def module_from_flat(arch: Architecture, theta) -> nn.Module:
    """An ordinary torch module for one genome (nn.Conv2d / nn.Linear).

    Args:
        arch: the network.
        theta: the flat weight vector, length ``arch.n_params`` (numpy or tensor),
            or a mapping from tensor name (``"conv1/w"``, ``"fc/b"``, ...; see
            ``arch.tensors()``) to an array of that tensor's shape (HWIO conv
            weights, (in, out) dense weights), such as an open ``h5py.File``.

    Returns:
        A float32 `nn.Module` in eval mode mapping (B, *arch.input_shape) NHWC
        floats to (B, n_outputs); its layers are ``module.layers[name]``
        (names as ``arch.layer_names()``).

    Example:
        >>> with h5py.File("agent.h5") as f:
        ...     net = module_from_flat(arch, f)
        >>> q = net(obs_to_input(frames))  # frames: uint8 (B, 84, 84, 4)
    """
    specs = arch.tensors()
    if isinstance(theta, Mapping):
        theta = np.concatenate([_named(theta, t, arch).ravel() for t in specs])
    theta = torch.as_tensor(np.asarray(theta, dtype=np.float32))
    if theta.shape != (arch.n_params,):
        raise ConfigError(f"theta for {arch.name!r} must have shape ({arch.n_params},), got {tuple(theta.shape)}")
    net = _Net(arch)
    with torch.no_grad():
        for i, layer in enumerate(net.layers.values()):
            w, b = specs[2 * i], specs[2 * i + 1]
            wt = theta[w.offset : w.offset + w.size].view(w.shape)
            # HWIO -> OIHW for a conv; (in, out) -> (out, in) for nn.Linear
            layer.weight.copy_(wt.permute(3, 2, 0, 1) if len(w.shape) == 4 else wt.t())
            layer.bias.copy_(theta[b.offset : b.offset + b.size])
    return net.eval()


def _named(tensors: Mapping, spec, arch: Architecture) -> np.ndarray:
    """One tensor of a name -> array mapping, checked against the architecture."""
    if spec.name not in tensors:
        raise ConfigError(f"weights for {arch.name!r} lack tensor {spec.name!r}; it needs {[t.name for t in arch.tensors()]}")
    a = np.asarray(tensors[spec.name], dtype=np.float32)
    if a.shape != spec.shape:
        raise ConfigError(f"tensor {spec.name!r} of {arch.name!r} must have shape {spec.shape}, got {a.shape}")
    return a
