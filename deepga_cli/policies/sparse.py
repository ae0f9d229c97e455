"""Forward passes of observations that equal a known background but for a few entries, bit for bit as dense.

The Image Hard Maze's frames are the same maze every step with the robot's
disk drawn over it (`deepga_cli.envs.maze.frames`): of an 84x84x4 observation
only ~150 of the 28,224 bytes differ from the bare maze, and they fall in a
few of the first conv layer's windows (1-4 of conv-tiny's 100 on random
drives). The other windows hold the background, so their outputs are those
of the background image:
`BackgroundPolicy.base` computes them once per individual (an episode's 400
steps reuse them), and `forward` recomputes only the windows the foreground
touches, with the same im2col and batched GEMM as `BatchedPolicy`. Later
layers run as in `BatchedPolicy`, on the same first-layer outputs.

The outputs are the dense forward's bit for bit, not just up to rounding: a
GEMM row of the first layer depends only on that window and the weights,
whatever other rows share the matrix, from some number of rows on (one alone
takes torch's matrix-vector path; MKL's AVX2 path on an AMD EPYC has other
kernels for fewer than 4 rows). That is a property of the BLAS, so it is
checked, not assumed (`least_rows`: random weights and windows, every row count
this path uses against the dense path's matrices), once per architecture,
device and thread count; the touched windows' matrices are padded to at least
that many rows, and where no row count agrees, or a call touches too many
windows to gain, `forward` runs the dense path itself. So a run, its `eval` and an exported net
agree exactly whichever path played them (docs/design.md, invariants 1-2).
"""

from __future__ import annotations

import numpy as np
import torch

from deepga_cli.errors import ConfigError
from deepga_cli.genome.arch import Architecture
from deepga_cli.policies.torch_net import ACTIVATIONS, BatchedPolicy, conv_layer, products, scale_uint8

MAX_GROUP = 8  # observations per individual the exactness check covers (EpisodeRunner's default group)
_LEAST_ROWS: dict[tuple, int] = {}  # least_rows: key -> result


class BackgroundPolicy(BatchedPolicy):
    """`BatchedPolicy` for observations that differ from `background` in a few listed entries.

    Args:
        arch: the network; its first layer must be a conv.
        background: uint8 array of ``arch.input_shape``, what every observation
            equals outside its foreground (e.g. ``MazeSlots.background``).
        device: torch device of the weights and observations.

    Example:
        >>> policy = BackgroundPolicy(conv_tiny(), slots.background)
        >>> base = policy.base(w)                              # once per individual
        >>> out = policy.act(w, obs, foreground=slots.foreground(idx), base=base)  # == BatchedPolicy's, bit for bit
    """

    def __init__(self, arch: Architecture, background, device="cpu"):
        super().__init__(arch, device)
        first = self._steps[0]
        if first.kind != "conv":
            raise ConfigError(f"a background forward needs a first conv layer; {arch.name!r} starts with {first.kind}")
        bg = torch.as_tensor(np.array(background, copy=True))
        if bg.dtype != torch.uint8 or tuple(bg.shape) != tuple(arch.input_shape):
            raise ConfigError(f"the background of {arch.name!r} must be uint8 of shape {tuple(arch.input_shape)}, "
                              f"got {bg.dtype} {tuple(bg.shape)}")
        self._bg = bg.to(self.device)
        self._windows = first.out_hw[0] * first.out_hw[1]
        self.base_size = self._windows * first.units
        self.max_rows = max(2, self._windows // 2)  # windows per individual beyond which the dense path is as cheap
        # flat offsets of a window's entries from its corner in the padded input, (kh, kw, C) order, counted in
        # int32 words when a pixel's channels make whole words (4 uint8 channels: one word)
        _, _, left, right = first.pads
        self._per_px = arch.input_shape[2] // 4 if arch.input_shape[2] % 4 == 0 else arch.input_shape[2]
        padded_w = arch.input_shape[1] + left + right
        kh, kw, c = np.meshgrid(np.arange(first.kernel), np.arange(first.kernel), np.arange(self._per_px), indexing="ij")
        self._offsets = ((kh * padded_w + kw) * self._per_px + c).reshape(-1)
        self.counts = {"touched": 0, "dense": 0}  # forward calls that recomputed the touched windows / ran dense

    def __repr__(self) -> str:
        return f"BackgroundPolicy({self.arch.name!r}, {self.n_params} params, device={str(self.device)!r})"

    @torch.no_grad()
    def base(self, weights) -> torch.Tensor:
        """float32 (K, base_size): each individual's first-layer pre-activations on the background, (H, W, C)
        order; a row's values never depend on the other rows."""
        weights = torch.as_tensor(weights, device=self.device)
        if weights.dtype != torch.float32 or weights.dim() != 2 or weights.shape[1] != self.n_params:
            raise ConfigError(f"weights for {self.arch.name!r} must be float32 of shape (K, {self.n_params}), "
                              f"got {weights.dtype} {tuple(weights.shape)}")
        K = weights.shape[0]
        if K == 0:
            return weights.new_zeros(0, self.base_size)
        first = self._steps[0]
        w = weights[:, first.w_off : first.w_off + first.w_size]
        b = weights[:, first.b_off : first.b_off + first.units].unsqueeze(1)
        return conv_layer(self._bg.expand(K, *self._bg.shape), w, b, first, K).reshape(K, self.base_size)

    def least_rows(self) -> int:
        """The least r such that a first-layer GEMM row gets the same bits in a matrix of any r..max_rows rows as
        in the dense path's matrices (one observation's windows, up to MAX_GROUP observations'), with the
        current threads; 0 where no such r <= max_rows exists."""
        key = self._key + (torch.get_num_threads(),)
        least = _LEAST_ROWS.get(key)
        if least is None:
            first = self._steps[0]
            depth = first.w_shape[0] * first.w_shape[1] * first.w_shape[2]
            gen = torch.Generator().manual_seed(2)
            w = (torch.randn(2, depth, first.units, generator=gen) * 0.05).to(self.device)
            b = torch.randn(2, 1, first.units, generator=gen).to(self.device)
            worst = 1  # the most rows seen to differ (one row always may: the matrix-vector path)
            with torch.inference_mode():
                for m in range(1, MAX_GROUP + 1):
                    full_x = torch.rand(2, m * self._windows, depth, generator=gen).to(self.device)
                    full = products(b, full_x, w)
                    for t in range(worst + 1, min(self.max_rows, m * self._windows) + 1):
                        pick = torch.randperm(m * self._windows, generator=gen)[:t].sort().values.to(self.device)
                        if not torch.equal(products(b, full_x[:, pick].contiguous(), w), full[:, pick]):
                            worst = t
            _LEAST_ROWS[key] = least = worst + 1 if worst < self.max_rows else 0
        return least

    @torch.no_grad()
    def forward(self, weights, obs, vector: bool = False, foreground=None, base=None) -> torch.Tensor:
        """Outputs of each individual on its own observations: `BatchedPolicy.forward`'s, bit for bit.

        Args:
            weights: float32 (K, n_params).
            obs: (K, M, *input_shape), uint8 images (as the env gives them).
            foreground: (i, top, left, bottom, right) int arrays: pixel
                rectangles [top, bottom) x [left, right) of observation i (of
                the K * M, row-major), outside which it equals the background
                in every channel (``slots.foreground``); None, or float
                observations, run the dense path.
            base: ``self.base(weights)``, if already known.
            vector: the dense layers' kernel, as in `BatchedPolicy.forward`.

        Returns:
            float32 (K, M, n_outputs).
        """
        weights, x = self._check(weights, obs)
        K, M = x.shape[:2]
        if foreground is None or x.dtype != torch.uint8 or K * M == 0 or M > MAX_GROUP:
            self.counts["dense"] += 1
            return super().forward(weights, x, vector)
        i, top, left, bottom, right = (np.asarray(a, dtype=np.int64).reshape(-1) for a in foreground)
        return self._forward_touched(weights, x, i, (top, left, bottom, right), base, vector)

    def _touched(self, n_obs: int, i: np.ndarray, box) -> np.ndarray:
        """Sorted indices (observation, window row, window column) of the first-layer windows that overlap a box
        (numpy: a few hundred boxes, where torch's per-call cost would dominate)."""
        first = self._steps[0]
        k, s, (pad_t, _, pad_l, _), (ho, wo) = first.kernel, first.stride, first.pads, first.out_hw
        top, left, bottom, right = box
        keep = (bottom > top) & (right > left)
        i, top, left, bottom, right = i[keep], top[keep] + pad_t, left[keep] + pad_l, bottom[keep] + pad_t, right[keep] + pad_l
        # window o covers padded pixels [o * s, o * s + k): it meets [a, b) when o * s < b and o * s + k > a
        first_h, last_h = np.maximum((top - k + s) // s, 0), np.minimum((bottom - 1) // s, ho - 1)
        first_w, last_w = np.maximum((left - k + s) // s, 0), np.minimum((right - 1) // s, wo - 1)
        touched = np.zeros(n_obs * ho * wo, dtype=bool)
        span_h = int((last_h - first_h).max()) + 1 if i.size else 0
        span_w = int((last_w - first_w).max()) + 1 if i.size else 0
        for a in range(span_h):
            oh = first_h + a
            for b in range(span_w):
                ow = first_w + b
                ok = (oh <= last_h) & (ow <= last_w)
                touched[((i * ho + oh) * wo + ow)[ok]] = True
        return np.flatnonzero(touched)

    def _forward_touched(self, weights, x, i, box, base, vector: bool) -> torch.Tensor:
        K, M = x.shape[:2]
        first = self._steps[0]
        k, s, (top, bottom, left, right), (ho, wo) = first.kernel, first.stride, first.pads, first.out_hw
        where = self._touched(K * M, i, box)
        obs_t, win = where // (ho * wo), where % (ho * wo)
        ind = obs_t // M  # individual of each touched window
        counts = np.bincount(ind, minlength=K)
        least = self.least_rows()
        rows = max(least, int(counts.max()))
        if rows > self.max_rows or not least:
            self.counts["dense"] += 1
            return super().forward(weights, x, vector)
        self.counts["touched"] += 1
        rank = np.arange(where.size) - (np.cumsum(counts) - counts)[ind]
        # im2col of the touched windows only, each individual's in its own matrix (zero rows pad; dropped):
        # a window's bytes, in the weight's (kh, kw, C) order, gathered by their flat offsets in the image
        flat = x.reshape(K * M, *x.shape[2:])
        if first.pads != (0, 0, 0, 0):
            flat = torch.nn.functional.pad(flat, (0, 0, left, right, top, bottom))
        flat = flat.contiguous()
        n, h, w_px, ch = flat.shape
        words = flat.view(torch.int32) if ch % 4 == 0 else flat  # a pixel's 4 channels move as one int32
        per_px = self._per_px
        corner = ((obs_t * h + (win // wo) * s) * w_px + (win % wo) * s) * per_px
        gather = torch.from_numpy(corner[:, None] + self._offsets).to(self.device)
        dest = torch.from_numpy(ind * rows + rank).to(self.device)
        patches = torch.zeros(K * rows, k * k * per_px, dtype=words.dtype, device=self.device)
        patches.index_copy_(0, dest, words.reshape(-1)[gather])
        patches = patches.view(torch.uint8).view(K, rows, k * k * ch)
        w = weights[:, first.w_off : first.w_off + first.w_size].view(K, k * k * ch, first.units)
        b = weights[:, first.b_off : first.b_off + first.units].unsqueeze(1)
        y = products(b, scale_uint8(patches), w)  # (K, rows, units)
        base = self.base(weights) if base is None else torch.as_tensor(base, device=self.device)
        if base.shape != (K, self.base_size):
            raise ConfigError(f"base for {K} individuals must have shape ({K}, {self.base_size}), got {tuple(base.shape)}")
        y1 = base.view(K, 1, self.base_size).expand(K, M, self.base_size).clone(memory_format=torch.contiguous_format)
        y1 = y1.view(K * M * ho * wo, first.units)  # a copy: the caller's base stays as it was
        y1[torch.from_numpy(where).to(self.device)] = y.view(K * rows, first.units)[dest]
        h1 = ACTIVATIONS[first.act](y1).view(K, M, ho, wo, first.units)
        if len(self._steps) == 1:
            return h1.reshape(K, M, self.n_outputs)
        return self._forward(weights, h1, start=1, vector=vector)
