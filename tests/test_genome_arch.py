"""Architecture descriptions: parameter counts, layout order, HWIO shapes and TensorFlow SAME padding."""

from __future__ import annotations

import pytest

from deepga_cli.errors import DgaArchitectureError
from deepga_cli.genome.arch import Architecture, Layer, conv_out, same_pads
from deepga_cli.policies.registry import ARCHITECTURES, atari_large, mlp, nature_dqn

PRESET_INPUTS = {"atari-large": (84, 84, 4), "nature-dqn": (84, 84, 4), "mlp": (376,), "mlp-small": (11,), "conv-small": (84, 84, 4),
                 "conv-tiny": (84, 84, 4)}


def test_paper_parameter_counts():
    assert atari_large(n_outputs=18).n_params == 4_052_658  # published_genomes.md
    assert nature_dqn(n_outputs=18).n_params == 1_693_362  # the usual Nature DQN count
    assert mlp((376,), 17).n_params == 166_673  # Humanoid: 376 -> 256 -> 256 -> 17
    assert mlp((348,), 17).n_params == 159_505  # Humanoid-v5: 348 inputs
    assert ARCHITECTURES["mlp-small"]().n_params == 1_506  # sensor Hard Maze: 11 -> 32 -> 32 -> 2
    assert ARCHITECTURES["conv-small"]().n_params == 178_418  # Image Hard Maze at a 2-core scale
    assert ARCHITECTURES["conv-tiny"]().n_params == 27_754  # 8x8x4x8 + 8, 800 x 32 + 32, 32 x 2 + 2


@pytest.mark.parametrize("actions", [3, 4, 6, 9, 18])
def test_atari_large_count_formula(actions):
    assert atari_large(n_outputs=actions).n_params == 4_043_424 + 513 * actions


def test_atari_large_layout_order_and_hwio_shapes():
    tensors = atari_large(n_outputs=18).tensors()
    assert [(t.name, t.shape) for t in tensors] == [
        ("conv1/w", (8, 8, 4, 32)), ("conv1/b", (32,)),
        ("conv2/w", (4, 4, 32, 64)), ("conv2/b", (64,)),
        ("conv3/w", (3, 3, 64, 64)), ("conv3/b", (64,)),
        ("fc/w", (11 * 11 * 64, 512)), ("fc/b", (512,)),
        ("out/w", (512, 18)), ("out/b", (18,)),
    ]
    assert [t.init for t in tensors] == ["scaled", "zeros"] * 5
    assert [t.std for t in tensors[::2]] == [1.0, 1.0, 1.0, 1.0, 0.1]
    assert [t.fan_in for t in tensors[::2]] == [8 * 8 * 4, 4 * 4 * 32, 3 * 3 * 64, 7744, 512]


def test_nature_dqn_flattens_7x7x64():
    shapes = {t.name: t.shape for t in nature_dqn(n_outputs=6).tensors()}
    assert shapes["fc/w"] == (7 * 7 * 64, 512)


def test_offsets_are_contiguous():
    for name, builder in ARCHITECTURES.items():
        arch = builder(input_shape=PRESET_INPUTS[name], n_outputs=5)
        pos = 0
        for t in arch.tensors():
            assert t.offset == pos, (name, t.name)
            pos += t.size
        assert pos == arch.n_params


def test_dense_layer_names():
    assert [t.name for t in mlp((8,), 3, hidden=(16,)).tensors()] == ["fc/w", "fc/b", "out/w", "out/b"]
    assert [t.name for t in mlp((8,), 3, hidden=(16, 16, 16)).tensors()][::2] == ["fc1/w", "fc2/w", "fc3/w", "out/w"]
    assert [t.name for t in mlp((8,), 3, hidden=()).tensors()] == ["out/w", "out/b"]
    assert mlp((376,), 17).layer_names() == ("fc1", "fc2", "out")


def test_tensorflow_same_padding():
    # conv1 pads 2/2, conv2 1 before and 2 after (asymmetric), conv3 1/1 (published_genomes.md).
    assert same_pads(84, 8, 4) == (2, 2)
    assert same_pads(21, 4, 2) == (1, 2)
    assert same_pads(11, 3, 1) == (1, 1)
    assert [conv_out(84, 8, 4, "same"), conv_out(21, 4, 2, "same"), conv_out(11, 3, 1, "same")] == [21, 11, 11]
    assert [conv_out(84, 8, 4, "valid"), conv_out(20, 4, 2, "valid"), conv_out(9, 3, 1, "valid")] == [20, 9, 7]
    assert same_pads(5, 1, 1) == (0, 0)


def test_json_round_trip_of_every_preset():
    for name, builder in ARCHITECTURES.items():
        for init in ("scaled", "normc"):
            arch = builder(input_shape=PRESET_INPUTS[name], n_outputs=7, init=init)
            assert Architecture.from_json(arch.to_json()) == arch


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda d: d["layers"].append({"kind": "conv", "units": 4, "act": "relu", "kernel": 3, "stride": 1, "padding": "same"}),
         "must be dense|conv layer must follow"),
        (lambda d: d["layers"][0].update(kind="lstm"), "kind must be one of"),
        (lambda d: d["layers"][0].update(units=0), "units must be an int"),
        (lambda d: d["layers"][0].update(units=16.0), "must be an integer"),
        (lambda d: d["layers"][0].update(units=True), "must be an integer"),
        (lambda d: d["layers"][0].update(act="gelu"), "activation"),
        (lambda d: d["layers"][0].update(dropout=0.5), "unknown keys"),
        (lambda d: d.update(input=["84"]), "input must be a list of integers"),
        (lambda d: d.update(input=[8, 8]), r"\(H, W, C\) or \(D,\)"),
        (lambda d: d.update(output="softmax"), "output must be one of"),
        (lambda d: d.update(init="xavier"), "init must be one of"),
        (lambda d: d.update(std_out="0.1"), "std_out must be a number"),
        (lambda d: d.update(std_out=-1), ">= 0"),
        (lambda d: d.update(std_hidden=10**400), "malformed"),
        (lambda d: d.update(extra=1), "unknown keys"),
        (lambda d: d.pop("layers"), "malformed"),
        (lambda d: d.update(layers=[]), "no layers"),
    ],
)
def test_malformed_descriptions_raise_architecture_errors(change, match):
    d = mlp((8,), 3, hidden=(16,)).to_json()
    change(d)
    with pytest.raises(DgaArchitectureError, match=match):
        Architecture.from_json(d)


def test_conv_that_leaves_no_pixels_in_either_dimension():
    tall = (Layer("conv", 4, kernel=8, stride=4), Layer("dense", 3, "linear"))
    with pytest.raises(DgaArchitectureError, match=r"leaves no pixels \(20x-1\)"):
        Architecture("x", (84, 2, 4), tall)  # the width, not only the height, must survive
    with pytest.raises(DgaArchitectureError, match="leaves no pixels"):
        Architecture("x", (2, 84, 4), tall)
    assert Architecture("x", (2, 84, 4), (Layer("conv", 4, kernel=8, stride=4, padding="same"), Layer("dense", 3))).n_params > 0


def test_too_many_parameters():
    with pytest.raises(DgaArchitectureError, match="more than 2\\^31"):
        mlp((1 << 16,), 3, hidden=(1 << 16,))
