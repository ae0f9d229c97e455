"""The named networks of the paper, as architecture descriptions.

`ARCHITECTURES` maps a name to a builder ``(input_shape, n_outputs, **options)
-> Architecture``; the CLI's `--arch` choices, the tests and the docs all come
from it.  Forward passes are in `deepga_cli.policies.torch_net`.
"""

from __future__ import annotations

from deepga_cli.errors import UnknownNameError
from deepga_cli.genome.arch import Architecture, Layer


def _dqn_convs(padding: str) -> tuple[Layer, ...]:
    # Mnih et al. 2015's "large" DQN torso: 32x8x8/4, 64x4x4/2, 64x3x3/1, ReLU.
    return (
        Layer("conv", 32, "relu", kernel=8, stride=4, padding=padding),
        Layer("conv", 64, "relu", kernel=4, stride=2, padding=padding),
        Layer("conv", 64, "relu", kernel=3, stride=1, padding=padding),
    )


def atari_large(input_shape=(84, 84, 4), n_outputs=18, output="argmax", init="scaled") -> Architecture:
    """The paper's 4M-parameter Atari net: DQN torso with TensorFlow SAME padding, 512 ReLU, linear head."""
    layers = _dqn_convs("same") + (Layer("dense", 512, "relu"), Layer("dense", n_outputs, "linear"))
    return Architecture("atari-large", tuple(input_shape), layers, output=output, init=init)


def nature_dqn(input_shape=(84, 84, 4), n_outputs=18, output="argmax", init="scaled") -> Architecture:
    """The same layers with VALID padding: the usual 1.7M-parameter Nature DQN."""
    layers = _dqn_convs("valid") + (Layer("dense", 512, "relu"), Layer("dense", n_outputs, "linear"))
    return Architecture("nature-dqn", tuple(input_shape), layers, output=output, init=init)


def mlp(input_shape=(376,), n_outputs=17, output="continuous", init="scaled", hidden=(256, 256),
        name="mlp") -> Architecture:
    """A tanh MLP (the paper's Humanoid policy: 2 x 256, linear outputs)."""
    layers = tuple(Layer("dense", h, "tanh") for h in hidden) + (Layer("dense", n_outputs, "linear"),)
    return Architecture(name, tuple(input_shape), layers, output=output, init=init)


def mlp_small(input_shape=(11,), n_outputs=2, output="continuous", init="scaled") -> Architecture:
    """A 2 x 32 tanh MLP: the sensor Hard Maze's network (Lehman & Stanley's were smaller still)."""
    return mlp(input_shape, n_outputs, output, init, hidden=(32, 32), name="mlp-small")


def conv_small(input_shape=(84, 84, 4), n_outputs=2, output="continuous", init="scaled") -> Architecture:
    """A small conv net (16x8x8/4, 32x4x4/2, 64 ReLU): the Image Hard Maze at a 2-core scale (~178k parameters)."""
    layers = (
        Layer("conv", 16, "relu", kernel=8, stride=4, padding="valid"),
        Layer("conv", 32, "relu", kernel=4, stride=2, padding="valid"),
        Layer("dense", 64, "relu"),
        Layer("dense", n_outputs, "linear"),
    )
    return Architecture("conv-small", tuple(input_shape), layers, output=output, init=init)


def conv_tiny(input_shape=(84, 84, 4), n_outputs=2, output="continuous", init="scaled") -> Architecture:
    """A tiny conv net (8x8x8/8 on non-overlapping patches, 32 ReLU): the Image Hard Maze on 2 cores in minutes.

    Layers: conv 8 filters 8x8 stride 8 VALID + ReLU (84x84x4 -> 10x10x8), dense 800 -> 32 + ReLU, dense
    32 -> n_outputs linear: 27,754 parameters for 2 outputs, ~5x faster per forward than conv-small.
    """
    layers = (
        Layer("conv", 8, "relu", kernel=8, stride=8, padding="valid"),
        Layer("dense", 32, "relu"),
        Layer("dense", n_outputs, "linear"),
    )
    return Architecture("conv-tiny", tuple(input_shape), layers, output=output, init=init)


ARCHITECTURES = {
    "atari-large": atari_large,
    "nature-dqn": nature_dqn,
    "mlp": mlp,
    "mlp-small": mlp_small,
    "conv-small": conv_small,
    "conv-tiny": conv_tiny,
}


def build_architecture(name: str, input_shape, n_outputs: int, **options) -> Architecture:
    """The registered architecture `name` for this input and output size."""
    try:
        builder = ARCHITECTURES[name]
    except KeyError:
        raise UnknownNameError(
            f"--arch {name!r} is not a known architecture; choose one of {sorted(ARCHITECTURES)}"
        ) from None
    return builder(input_shape=input_shape, n_outputs=n_outputs, **options)
