"""A decoded genome as a network other tools run: a plain torch module, its .pt state_dict, and ONNX.

`PolicyNet` is one genome's network as ordinary torch layers (nn.Conv2d /
nn.Linear, from `policies.torch_net.module_from_flat`) behind the input step
deepga's own workers apply: it takes observations exactly as the
environment gives them (uint8 NHWC frames, or float vectors) and scales the
frames to [0, 1] (or normalises and clips the vectors with the genome's
stored statistics) itself, so a user feeds it raw observations.  Its
outputs are those of deepga's batched forward to float rounding (a different
summation order: within 1e-5, tests/test_netexport.py); its actions
(`act`: argmax, ties to the lowest index, or the raw continuous outputs) are
deepga's.

Its state_dict holds tensors only, the architecture included as a uint8
tensor of its JSON (``arch_json``), so a ``.pt`` file loads with
``torch.load`` and ``weights_only=True`` and rebuilds with
`PolicyNet.from_state_dict` (deepga itself never unpickles anything: the
loading is the user's own ``torch.load`` call).  The ONNX file is that module exported at
`ONNX_OPSET` with a dynamic batch: input ``obs`` (B, *input_shape) in the
environment's dtype, outputs ``outputs`` (B, n_outputs) float32 and, for a
discrete action set, ``action`` (B,) int64; deepga's export attributes
(params_sha256, architecture, env) are in its metadata_props.
"""

from __future__ import annotations

import io
import json
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from deepga_cli.engine.weight_formats import FORMATS, ONNX_OPSET
from deepga_cli.engine.worker import NORM_CLIP
from deepga_cli.errors import ConfigError, DependencyMissingError
from deepga_cli.genome import export as h5_export
from deepga_cli.genome.arch import Architecture
from deepga_cli.genome.atomic import write_atomic
from deepga_cli.genome.dga import GenomeFile
from deepga_cli.policies.torch_net import module_from_flat

class PolicyNet(nn.Module):
    """One genome's network as a plain torch module that takes raw observations.

    Args:
        arch: the network (an `Architecture`, or its JSON as a .dga header or
            `deepga info --json` gives it).
        obs_norm: whether the network normalises vector inputs (the genome
            stores a mean and std: MuJoCo runs with --obs-norm-policies).

    Example:
        >>> net = PolicyNet.from_state_dict(state)  # state: net.pt read by torch.load with weights_only=True
        >>> actions = net.act(torch.as_tensor(frames))  # frames: uint8 (B, 84, 84, 4)
    """

    def __init__(self, arch: Architecture | dict, obs_norm: bool = False):
        super().__init__()
        if isinstance(arch, dict):
            arch = Architecture.from_json(arch)
        self.arch = arch
        self.body = module_from_flat(arch, np.zeros(arch.n_params, np.float32))
        text = json.dumps(arch.to_json(), sort_keys=True).encode()
        self.register_buffer("arch_json", torch.frombuffer(bytearray(text), dtype=torch.uint8))
        self.images = len(arch.input_shape) == 3
        if obs_norm:
            self.register_buffer("obs_mean", torch.zeros(arch.input_shape))
            self.register_buffer("obs_std", torch.ones(arch.input_shape))
        else:
            self.obs_mean = self.obs_std = None
        self.eval()

    @classmethod
    def from_state_dict(cls, state: dict) -> PolicyNet:
        """The module a `.pt` file's state_dict describes, loaded with it."""
        if "arch_json" not in state:
            raise ConfigError("this state_dict has no 'arch_json' tensor: it was not written by `deepga decode -o NET.pt`")
        arch = json.loads(bytes(state["arch_json"].tolist()).decode())
        net = cls(arch, obs_norm="obs_mean" in state)
        net.load_state_dict(state)
        return net

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """(B, *arch.input_shape) observations as the env gives them -> (B, n_outputs) float32."""
        if obs.dtype == torch.uint8:
            x = obs.to(torch.float32) / 255.0
        else:
            x = obs.to(torch.float32)
        if self.obs_mean is not None:
            x = torch.clamp((x - self.obs_mean) / self.obs_std, -NORM_CLIP, NORM_CLIP)
        return self.body(x)

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """Actions: int64 (B,) argmax for a discrete action set, else the (B, n_outputs) outputs."""
        out = self(obs)
        return torch.argmax(out, dim=-1) if self.arch.output == "argmax" else out


def policy_net(arch: Architecture, theta: np.ndarray, obs_norm: tuple | None = None) -> PolicyNet:
    """A `PolicyNet` holding the flat weights `theta` (and the (mean, std) input statistics, if any)."""
    net = PolicyNet(arch, obs_norm is not None)
    net.body = module_from_flat(arch, theta)
    if obs_norm is not None:
        mean, std = (torch.as_tensor(np.asarray(a, np.float32).reshape(arch.input_shape)) for a in obs_norm)
        net.obs_mean.copy_(mean)
        net.obs_std.copy_(std)
    return net.eval()


def save_pt(path, net: PolicyNet) -> None:
    """The module's state_dict (tensors only) as a torch file, written atomically."""
    buf = io.BytesIO()
    torch.save({k: v.detach().clone() for k, v in net.state_dict().items()}, buf)
    write_atomic(Path(path), buf.getvalue())


class _Exported(nn.Module):
    """What the ONNX graph computes: outputs, and the argmax action for a discrete action set."""

    def __init__(self, net: PolicyNet):
        super().__init__()
        self.net = net

    def forward(self, obs):
        out = self.net(obs)
        if self.net.arch.output == "argmax":
            return out, torch.argmax(out, dim=-1)
        return out


def _onnx():
    try:
        import onnx
    except ImportError:
        raise DependencyMissingError("writing .onnx needs the onnx package, which is not installed;"
                                     " install it with `pip install 'deepga[onnx]'`") from None
    return onnx


def save_onnx(path, net: PolicyNet, metadata: dict | None = None) -> None:
    """Export `net` as ONNX (opset `ONNX_OPSET`, dynamic batch), `metadata` in metadata_props; written atomically."""
    onnx = _onnx()
    arch = net.arch
    dtype = torch.uint8 if net.images else torch.float32
    example = torch.zeros((2, *arch.input_shape), dtype=dtype)
    outputs = ["outputs", "action"] if arch.output == "argmax" else ["outputs"]
    buf = io.BytesIO()
    kw = dict(opset_version=ONNX_OPSET, input_names=["obs"], output_names=outputs,
              dynamic_axes={name: {0: "batch"} for name in ["obs", *outputs]})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation and shape-inference notes
        try:
            torch.onnx.export(_Exported(net), (example,), buf, dynamo=False, **kw)
        except TypeError:  # torch < 2.5 has no `dynamo` argument; its exporter is this one
            torch.onnx.export(_Exported(net), (example,), buf, **kw)
    model = onnx.load_from_string(buf.getvalue())
    for key, value in sorted((metadata or {}).items()):
        entry = model.metadata_props.add()
        entry.key, entry.value = key, str(value)
    model.producer_name = "deepga"
    write_atomic(Path(path), model.SerializeToString())


def write_weights(path, gf: GenomeFile, theta: np.ndarray, file_sha256: str, fmt: str) -> dict:
    """Write a decoded genome in `fmt` (see `FORMATS`); returns deepga's export attributes (params_sha256, ...)."""
    if fmt in ("h5", "npz"):
        return h5_export.export(path, gf, theta, file_sha256, fmt)
    if fmt == "onnx":
        _onnx()  # before any work: a missing package fails in a second
    attrs = h5_export.attributes(gf, theta, file_sha256)
    norm = None if gf.obs_mean is None else (gf.obs_mean, gf.obs_std)
    net = policy_net(gf.arch, theta, norm)
    if fmt == "pt":
        save_pt(path, net)
    elif fmt == "onnx":
        save_onnx(path, net, attrs)
    else:
        raise ConfigError(f"--format {fmt!r} is not a weights format; choose one of {', '.join(FORMATS)}")
    return attrs


def recorded_observations(gf: GenomeFile, theta: np.ndarray, n: int = 100, seed: int = 0) -> np.ndarray:
    """`n` observations met playing `gf`'s weights `theta` in its environment, 30% of the moves random so the
    screens vary: the inputs an export is checked on against deepga's own forward."""
    from deepga_cli.envs import make_slots, resolve_env
    from deepga_cli.policies.torch_net import BatchedPolicy

    policy, w = BatchedPolicy(gf.arch), torch.as_tensor(theta)[None]
    slots = make_slots(resolve_env(gf.env["id"], profile=gf.env["profile"]), 1, 20_000)
    rng, frames = np.random.default_rng(seed), []
    try:
        obs = slots.reset_slots([0], [7])
        while len(frames) < n:
            frames.append(np.array(obs[0]))
            action = int(policy.act(w, torch.as_tensor(obs[None, :1]))[0, 0])
            if rng.random() < 0.3:
                action = int(rng.integers(gf.arch.n_outputs))
            obs, _, done, _ = slots.step(np.array([action]))
            if done[0]:
                obs = slots.reset_slots([0], [len(frames)])
    finally:
        slots.close()
    return np.stack(frames)
