"""Which network a run trains when `--arch` is not given: one that fits the env's observations.

A preset names a network for its own env (the paper's 4M-parameter conv net
for Atari, the 2 x 32 MLP for the sensor Hard Maze). Asked for another env,
the preset's network is kept when it fits that env's observations (a conv
net for images, a dense one for vectors), so every run that worked before
trains the same network; otherwise the env's family names its default
(`deepga_cli.envs.default_network`: the MLP for vectors, a conv net for
images).
"""

from __future__ import annotations

from dataclasses import dataclass

from deepga_cli.engine.config import TrainConfig
from deepga_cli.envs import default_network, env_info, resolve_env
from deepga_cli.policies.registry import ARCHITECTURES


@dataclass(frozen=True)
class NetworkChoice:
    """The network a run gets and why."""

    config: TrainConfig  # the config with `arch` settled
    reason: str | None  # None: the config's own network; else one line for the run's start saying which and why


def takes_images(arch_name: str) -> bool:
    """Whether a registered network starts with a conv layer (it takes HxWxC images, not vectors)."""
    return ARCHITECTURES[arch_name]().layers[0].kind == "conv"


def choose_network(config: TrainConfig) -> NetworkChoice:
    """`config` with a network that fits its env: its own `arch` if that fits the observations, else the default.

    Example:
        >>> choose_network(PRESETS["atari"].replace(env="CartPole-v1")).config.arch
        'mlp'
    """
    spec = resolve_env(config.env, profile=config.profile)
    info = env_info(spec)
    kind = "image" if info.observes_images else "vector"
    if takes_images(config.arch) == info.observes_images:
        return NetworkChoice(config, None)
    arch = default_network(spec, info)
    return NetworkChoice(config.replace(arch=arch), f"network {arch}: the default for the {kind} observations of"
                                                    f" {spec.id} (the preset's {config.arch} does not fit; --arch to"
                                                    " choose another)")
