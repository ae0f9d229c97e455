"""Batched forward passes against an independent numpy reference (published_genomes.md formulas)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from deepga_cli.errors import ConfigError
from deepga_cli.genome.arch import Architecture, Layer
from deepga_cli.policies.registry import ARCHITECTURES, atari_large, build_architecture, conv_tiny, mlp, nature_dqn
from deepga_cli.policies.sparse import BackgroundPolicy
from deepga_cli.policies.torch_net import BatchedPolicy, module_from_flat, obs_to_input

PRESET_INPUTS = {"atari-large": (84, 84, 4), "nature-dqn": (84, 84, 4), "mlp": (376,), "mlp-small": (11,), "conv-small": (84, 84, 4),
                 "conv-tiny": (84, 84, 4)}


# --- the reference: written from the spec, sharing no code with the policy ----------


def ref_shapes(arch: Architecture) -> list[tuple[int, ...]]:
    """Tensor shapes in flat order: conv HWIO, dense (in, out), each followed by its bias."""
    shapes = []
    if len(arch.input_shape) == 3:
        h, w, c = arch.input_shape
    else:
        h = w = None
        (c,) = arch.input_shape
    for layer in arch.layers:
        if layer.kind == "conv":
            shapes.append((layer.kernel, layer.kernel, c, layer.units))
            h, w = (ref_out(h, layer), ref_out(w, layer))
        else:
            shapes.append(((h * w * c) if h is not None else c, layer.units))
            h = w = None
        c = layer.units
        shapes.append((layer.units,))
    return shapes


def ref_out(size: int, layer: Layer) -> int:
    if layer.padding == "same":
        return math.ceil(size / layer.stride)
    return (size - layer.kernel) // layer.stride + 1


def ref_pads(size: int, k: int, s: int) -> tuple[int, int]:
    """TensorFlow SAME: pad_total = max((out - 1) * s + k - in, 0), the odd pixel after."""
    out = math.ceil(size / s)
    total = max((out - 1) * s + k - size, 0)
    return total // 2, total - total // 2


def ref_conv(x: np.ndarray, w: np.ndarray, b: np.ndarray, layer: Layer) -> np.ndarray:
    """HWIO conv of one HWC image by explicit patches, float64."""
    k, s = layer.kernel, layer.stride
    h, wd, c = x.shape
    (pt, pb), (pl, pr) = ((ref_pads(h, k, s), ref_pads(wd, k, s)) if layer.padding == "same" else ((0, 0), (0, 0)))
    xp = np.zeros((h + pt + pb, wd + pl + pr, c))
    xp[pt : pt + h, pl : pl + wd] = x
    oh, ow = ref_out(h, layer), ref_out(wd, layer)
    out = np.empty((oh, ow, layer.units))
    for i in range(oh):
        for j in range(ow):
            out[i, j] = np.tensordot(xp[i * s : i * s + k, j * s : j * s + k], w, axes=3) + b
    return out


def ref_forward(arch: Architecture, theta: np.ndarray, x: np.ndarray) -> np.ndarray:
    """One individual, one observation: conv stack, (H, W, C) flatten, dense layers."""
    tensors, off = [], 0
    for shape in ref_shapes(arch):
        n = math.prod(shape)
        tensors.append(theta[off : off + n].astype(np.float64).reshape(shape))
        off += n
    assert off == theta.size
    x = x.astype(np.float64)
    for i, layer in enumerate(arch.layers):
        w, b = tensors[2 * i], tensors[2 * i + 1]
        x = ref_conv(x, w, b, layer) if layer.kind == "conv" else x.reshape(-1) @ w + b
        x = {"relu": lambda v: np.maximum(v, 0), "tanh": np.tanh, "linear": lambda v: v}[layer.act](x)
    return x


def random_theta(arch: Architecture, rng: np.random.Generator) -> np.ndarray:
    """Weights ~ N(0, 1/fan_in) and biases ~ N(0, 0.1^2): activations of order 1."""
    parts = []
    for shape in ref_shapes(arch):
        scale = 0.1 if len(shape) == 1 else 1 / math.sqrt(math.prod(shape[:-1]))
        parts.append(rng.standard_normal(math.prod(shape)) * scale)
    return np.concatenate(parts).astype(np.float32)


def random_obs(arch: Architecture, rng: np.random.Generator, *lead: int) -> np.ndarray:
    return rng.random((*lead, *arch.input_shape), dtype=np.float32)


ARCHS = [atari_large(), nature_dqn(), mlp(), conv_tiny()]  # conv-tiny: kernel = stride (non-overlapping patches)


# --- correctness ------------------------------------------------------------------------


@pytest.mark.parametrize("vector", [False, True], ids=["matrix", "vector"])
@pytest.mark.parametrize("arch", ARCHS, ids=lambda a: a.name)
def test_matches_numpy_reference(arch, vector):
    rng = np.random.default_rng(0)
    K, M = 2, 2
    thetas = np.stack([random_theta(arch, rng) for _ in range(K)])
    obs = random_obs(arch, rng, K, M)
    got = BatchedPolicy(arch).forward(torch.from_numpy(thetas), torch.from_numpy(obs), vector=vector).numpy()
    want = np.array([[ref_forward(arch, thetas[k], obs[k, m]) for m in range(M)] for k in range(K)])
    assert got.shape == (K, M, arch.n_outputs) and got.dtype == np.float32
    assert np.abs(want).max() > 0.1  # the comparison is not between near-zeros
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("arch", [nature_dqn(), mlp()], ids=lambda a: a.name)
def test_individuals_are_independent(arch):
    """K individuals at once equal K separate forwards, in any order."""
    rng = np.random.default_rng(1)
    K, M = 5, 3
    w = torch.from_numpy(np.stack([random_theta(arch, rng) for _ in range(K)]))
    x = torch.from_numpy(random_obs(arch, rng, K, M))
    policy = BatchedPolicy(arch)
    batched = policy(w, x)
    singles = torch.cat([policy(w[k : k + 1], x[k : k + 1]) for k in range(K)])
    torch.testing.assert_close(batched, singles, rtol=1e-5, atol=1e-6)
    perm = torch.tensor([3, 0, 4, 2, 1])
    torch.testing.assert_close(policy(w[perm], x[perm]), batched[perm], rtol=1e-5, atol=1e-6)
    # observations within an individual are independent too
    torch.testing.assert_close(policy(w, x[:, :1]), batched[:, :1], rtol=1e-5, atol=1e-6)


def test_same_padding_is_asymmetric_like_tensorflow():
    """atari-large's conv2 geometry (21 -> 11, 4x4 stride 2) pads 1 before and 2 after.

    One filter with a single 1 at kernel row 3, column 0 reads input pixel
    (2i + 2, 2j - 1): the symmetric or "extra pixel first" conventions read other pixels.
    """
    arch = Architecture(
        "pad-probe",
        (21, 21, 1),
        (Layer("conv", 1, "linear", kernel=4, stride=2, padding="same"), Layer("dense", 121, "linear")),
        output="continuous",
    )
    theta = np.zeros(arch.n_params, np.float32)
    theta[3 * 4 + 0] = 1.0  # conv1/w[3, 0, 0, 0], HWIO row-major
    dense_w = 16 + 1  # conv1/w has 16 entries, conv1/b one
    theta[dense_w : dense_w + 121 * 121] = np.eye(121, dtype=np.float32).ravel()  # dense = identity
    img = np.arange(1, 21 * 21 + 1, dtype=np.float32).reshape(21, 21, 1) / 441
    out = BatchedPolicy(arch)(torch.from_numpy(theta)[None], torch.from_numpy(img)[None, None])
    out = out.numpy().reshape(11, 11)

    def reading(before: int) -> np.ndarray:
        want = np.zeros((11, 11), np.float32)
        for i in range(11):
            for j in range(11):
                r, c = 2 * i + 3 - before, 2 * j - before
                if 0 <= r < 21 and 0 <= c < 21:
                    want[i, j] = img[r, c, 0]
        return want

    np.testing.assert_allclose(out, reading(before=1), rtol=1e-6)
    assert out[0, 0] == 0 and out[10, 0] == 0 and out[0, 1] == img[2, 1, 0]  # borders: pad 1 left, 2 below
    assert not np.allclose(reading(1), reading(2))  # so the test tells the conventions apart
    np.testing.assert_allclose(out.ravel(), ref_forward(arch, theta, img), rtol=1e-6)


def test_argmax_ties_go_to_the_lowest_index():
    arch = nature_dqn(n_outputs=6)
    policy = BatchedPolicy(arch)
    out_b = arch.tensors()[-1]
    w = torch.zeros(3, arch.n_params)
    w[0, out_b.offset : out_b.offset + 6] = torch.tensor([0.0, 2.0, 1.0, 2.0, 2.0, -1.0])
    w[1, out_b.offset : out_b.offset + 6] = torch.tensor([-1.0, -1.0, -3.0, -1.0, -2.0, -5.0])
    # individual 2: all outputs 0 -> action 0
    x = torch.rand(3, 4, *arch.input_shape)
    actions = policy.act(w, x)
    assert actions.dtype == torch.int64 and actions.shape == (3, 4)
    assert actions.tolist() == [[1] * 4, [0] * 4, [0] * 4]


def test_act_continuous_returns_raw_outputs():
    arch = mlp()
    rng = np.random.default_rng(2)
    w = torch.from_numpy(random_theta(arch, rng))[None]
    x = torch.from_numpy(random_obs(arch, rng, 1, 2))
    policy = BatchedPolicy(arch)
    assert torch.equal(policy.act(w, x), policy.forward(w, x))


@pytest.mark.parametrize("arch", ARCHS, ids=lambda a: a.name)
def test_module_from_flat_agrees(arch):
    rng = np.random.default_rng(3)
    theta = random_theta(arch, rng)
    obs = random_obs(arch, rng, 3)
    net = module_from_flat(arch, theta)
    assert list(net.layers) == list(arch.layer_names())
    assert sum(p.numel() for p in net.parameters()) == arch.n_params
    with torch.no_grad():
        got = net(torch.from_numpy(obs))
    want = BatchedPolicy(arch)(torch.from_numpy(theta)[None], torch.from_numpy(obs)[None])[0]
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-5)


def test_module_from_flat_loads_named_tensors_and_hdf5(tmp_path):
    """The same network from a name -> HWIO/(in, out) array mapping, e.g. an HDF5 file."""
    h5py = pytest.importorskip("h5py")
    arch = nature_dqn(n_outputs=4)
    rng = np.random.default_rng(5)
    theta = random_theta(arch, rng)
    named = {t.name: theta[t.offset : t.offset + t.size].reshape(t.shape) for t in arch.tensors()}
    obs = torch.from_numpy(random_obs(arch, rng, 2))
    want = module_from_flat(arch, theta)(obs)
    assert torch.equal(module_from_flat(arch, named)(obs), want)
    with h5py.File(tmp_path / "agent.h5", "w") as f:
        for name, a in named.items():
            f[name] = a  # "conv1/w" makes group conv1, dataset w
    with h5py.File(tmp_path / "agent.h5", "r") as f:
        assert torch.equal(module_from_flat(arch, f)(obs), want)
    with pytest.raises(ConfigError, match="fc/b"):
        module_from_flat(arch, {k: v for k, v in named.items() if k != "fc/b"})
    with pytest.raises(ConfigError, match="conv2/w"):
        module_from_flat(arch, {**named, "conv2/w": named["conv2/w"].transpose(3, 2, 0, 1)})


def test_forward_is_deterministic_and_accepts_strided_weights():
    arch = nature_dqn()
    rng = np.random.default_rng(4)
    big = torch.from_numpy(np.stack([random_theta(arch, rng) for _ in range(4)]))
    w = big[::2]  # rows 0 and 2: a strided view, not copied by the caller
    x = torch.from_numpy(random_obs(arch, rng, 2, 1))
    policy = BatchedPolicy(arch)
    a = policy(w, x)
    assert torch.equal(a, policy(w, x))
    assert torch.equal(a, policy(w.contiguous(), x))


# --- shapes, registry and errors --------------------------------------------------------


@pytest.mark.parametrize("name", sorted(ARCHITECTURES))
def test_every_preset_runs_with_its_shapes(name):
    arch = ARCHITECTURES[name](input_shape=PRESET_INPUTS[name], n_outputs=7)
    policy = BatchedPolicy(arch)
    assert policy.n_outputs == arch.n_outputs == 7
    assert policy.n_params == sum(math.prod(s) for s in ref_shapes(arch))
    out = policy(torch.zeros(2, arch.n_params), torch.zeros(2, 3, *arch.input_shape))
    assert out.shape == (2, 3, 7) and out.dtype == torch.float32
    assert policy(torch.zeros(0, arch.n_params), torch.zeros(0, 3, *arch.input_shape)).shape == (0, 3, 7)


def test_paper_parameter_counts():
    assert BatchedPolicy(atari_large()).n_params == 4_052_658
    assert BatchedPolicy(nature_dqn()).n_params == 1_693_362
    assert BatchedPolicy(mlp()).n_params == 166_673  # the paper's "~167k"


def test_obs_to_input_divides_uint8_by_255():
    img = np.array([[0, 1, 128, 255]], np.uint8)
    x = obs_to_input(img)
    assert x.dtype == torch.float32
    np.testing.assert_array_equal(x.numpy(), img.astype(np.float32) / np.float32(255))
    assert x[0, 3] == 1.0
    assert obs_to_input(np.ones(3, np.float64)).dtype == torch.float32
    with pytest.raises(ConfigError, match="int64"):
        obs_to_input(np.ones(3, np.int64))  # not silently taken as already scaled


def test_bad_inputs_raise_typed_errors():
    arch = mlp()
    policy = BatchedPolicy(arch)
    good_w, good_x = torch.zeros(2, arch.n_params), torch.zeros(2, 1, 376)
    with pytest.raises(ConfigError, match="shape"):
        policy(torch.zeros(2, arch.n_params - 1), good_x)
    with pytest.raises(ConfigError, match="float32"):
        policy(good_w.double(), good_x)
    with pytest.raises(ConfigError, match="376"):
        policy(good_w, torch.zeros(2, 1, 375))
    with pytest.raises(ConfigError, match="individuals"):
        policy(good_w, torch.zeros(3, 1, 376))
    with pytest.raises(ConfigError, match="obs_to_input"):  # uint8 is for images; a vector net needs it scaled
        policy(good_w, torch.zeros(2, 1, 376, dtype=torch.uint8))
    with pytest.raises(ConfigError, match="float32 or uint8 images"):
        BatchedPolicy(nature_dqn())(torch.zeros(1, 1_693_362), torch.zeros(1, 1, 84, 84, 4, dtype=torch.int64))
    with pytest.raises(ConfigError, match="theta"):
        module_from_flat(arch, np.zeros(5, np.float32))


@pytest.mark.parametrize("arch", ARCHS, ids=lambda a: a.name)
def test_the_vector_kernel_gives_an_observation_the_bits_it_gets_alone(arch):
    """Invariant 2 for the matrix-vector kernel (a genome's only episode): whatever individuals, in whatever
    order, and whatever other observations of its own share the call, an observation's outputs are the same bits."""
    rng = np.random.default_rng(3)
    K, M = 5, 3
    w = torch.from_numpy(np.stack([random_theta(arch, rng) for _ in range(K)]))
    x = torch.from_numpy(random_obs(arch, rng, K, M))
    policy = BatchedPolicy(arch)
    full = policy.forward(w, x, vector=True)
    for k in range(K):
        for m in range(M):
            one = policy.forward(w[k : k + 1], x[k : k + 1, m : m + 1], vector=True)
            assert torch.equal(one, full[k : k + 1, m : m + 1])
    perm = torch.tensor([3, 0, 4, 2, 1])
    assert torch.equal(policy.forward(w[perm], x[perm, :1], vector=True), full[perm, :1])
    torch.testing.assert_close(full, policy.forward(w, x), rtol=1e-4, atol=1e-5)  # the other kernel: close, not equal


def test_nonzero_sums_skip_zero_inputs_exactly_and_keep_each_row_alone():
    """The vector kernel of a big ReLU-fed dense layer: each row the sum of its non-zero inputs' weight rows, in
    input order; the zeros it skips would add nothing (the same bits as the sum over every input), a row of zeros
    gives the bias, and a row's bits do not depend on the rows or individuals beside it."""
    import torch.nn.functional as F

    from deepga_cli.policies.torch_net import nonzero_sums

    gen = torch.Generator().manual_seed(5)
    K, r, n, o = 3, 4, 1000, 64
    w = torch.randn(K, n, o, generator=gen) * 0.05
    x = torch.relu(torch.randn(K, r, n, generator=gen))
    x[0, 1] = 0.0
    x[1, 2, ::3] = -0.0  # a ReLU may give -0.0: skipped like +0.0
    b = torch.randn(K, 1, o, generator=gen)
    got = nonzero_sums(b, x, w)
    every = torch.arange(n).repeat(r)  # every input of every row, the zeros included
    dense = torch.stack([F.embedding_bag(every, w[k], torch.arange(0, r * n, n), mode="sum",
                                         per_sample_weights=x[k].reshape(-1)) + b[k] for k in range(K)])
    assert torch.equal(got, dense)
    assert torch.equal(got[0, 1], b[0, 0])
    for k in range(K):
        for m in range(r):
            assert torch.equal(nonzero_sums(b[k : k + 1], x[k : k + 1, m : m + 1], w[k : k + 1]), got[k : k + 1, m : m + 1])
    torch.testing.assert_close(got, torch.baddbmm(b, x, w), rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("arch, layers", [(atari_large(), 1), (nature_dqn(), 1), (build_architecture(
    "conv-small", (84, 84, 4), 2), 0), (mlp(), 0)], ids=lambda a: getattr(a, "name", a))
def test_the_vector_kernel_takes_nonzero_sums_in_big_relu_fed_layers_only(arch, layers, monkeypatch):
    """Which dense layers sum their non-zero inputs is a property of the net (ReLU-fed, >= 2**20 weights: the
    Atari nets' first dense layer), never of the batch; the matrix kernel and small layers keep the products."""
    from deepga_cli.policies import torch_net

    calls = []
    real = torch_net.nonzero_sums
    monkeypatch.setattr(torch_net, "nonzero_sums", lambda *a: calls.append(a[1].shape) or real(*a))
    rng = np.random.default_rng(4)
    w = torch.from_numpy(np.stack([random_theta(arch, rng) for _ in range(2)]))
    x = torch.from_numpy(random_obs(arch, rng, 2, 1))
    policy = BatchedPolicy(arch)
    policy.forward(w, x, vector=True)
    assert calls == [(2, 1, 7744 if arch.name == "atari-large" else 3136)] * layers
    policy.forward(w, x, vector=False)
    assert len(calls) == layers


def _placed_blas(monkeypatch, differs):
    """torch.baddbmm as a BLAS that computes some products otherwise (`differs(b, x, w)`: a bool mask of the
    batch items given other last bits), as MKL's AVX2 path on an AMD EPYC does; the checks' caches emptied."""
    from deepga_cli.policies import sparse, torch_net

    real = torch.baddbmm

    def baddbmm(b, x, w):
        y = real(b, x, w)
        odd = differs(b, x, w)
        y[odd] = torch.nextafter(y[odd], torch.full_like(y[odd], math.inf))
        return y

    monkeypatch.setattr(torch, "baddbmm", baddbmm)
    monkeypatch.setattr(torch_net, "_BATCH_SAME", {})
    monkeypatch.setattr(sparse, "_LEAST_ROWS", {})


def test_an_individual_gets_its_bits_alone_where_a_batched_product_depends_on_its_place(monkeypatch):
    """Invariant 2 on a BLAS that treats a batch's items by their place in it (every second item other last
    bits, as MKL's AVX2 path does on an AMD EPYC for a 512 x 18 or 256 x 17 product of one row): the policy
    checks the batched call once per layout and makes such products one individual at a time."""
    rng = np.random.default_rng(8)
    arch = mlp()
    K = 5
    w = torch.from_numpy(np.stack([random_theta(arch, rng) for _ in range(K)]))
    x = torch.from_numpy(random_obs(arch, rng, K, 1))
    alone = torch.cat([BatchedPolicy(arch).forward(w[k : k + 1], x[k : k + 1], vector=True) for k in range(K)])
    _placed_blas(monkeypatch, lambda b, x, w: torch.arange(x.shape[0]) % 2 == 1)
    policy = BatchedPolicy(arch)
    assert torch.equal(policy.forward(w, x, vector=True), alone)
    b, x, w = torch.rand(2, 1, 3), torch.rand(2, 1, 4), torch.rand(2, 4, 3)  # the fake BLAS does differ by place:
    assert not torch.equal(torch.baddbmm(b, x, w), torch.cat([torch.baddbmm(b[k:k + 1], x[k:k + 1], w[k:k + 1])
                                                              for k in range(2)]))


def test_the_background_forward_pads_to_the_rows_where_a_blas_agrees(monkeypatch):
    """A BLAS whose matrices of 1-3 rows take other kernels (MKL's AVX2 path on an AMD EPYC): the touched
    windows' matrices are padded to 4 rows, so the background forward still matches the dense one and runs."""
    from deepga_cli.envs.maze import MazeSlots

    _placed_blas(monkeypatch, lambda b, x, w: torch.full((x.shape[0],), x.shape[1] < 4))
    arch = conv_tiny()
    n = 4
    slots = MazeSlots("image-hard-maze", n)
    dense, sparse = BatchedPolicy(arch), BackgroundPolicy(arch, slots.background)
    assert sparse.least_rows() == 4
    w = torch.randn(n, arch.n_params, generator=torch.Generator().manual_seed(6)) * 0.05
    obs = slots.reset_slots(np.arange(n), np.zeros(n, np.int64))
    rng = np.random.default_rng(2)
    with torch.inference_mode():
        for _ in range(5):
            x = torch.from_numpy(obs).view(n, 1, 84, 84, 4)
            assert torch.equal(sparse.act(w, x, vector=True, foreground=slots.foreground(np.arange(n))),
                               dense.act(w, x, vector=True))
            obs, *_ = slots.step(rng.uniform(-0.7, 0.7, (n, 2)))
    assert sparse.counts["touched"] >= 2  # the frames after the zero ones took the touched windows' path


@pytest.mark.parametrize("threads", [1, 2])
def test_one_individual_alone_gets_the_bits_it_gets_in_a_batch(threads):
    """An episode must not depend on what else is in play: K = 1 takes torch's other GEMM path unless padded."""

    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        arch = mlp((348,), 17)
        policy = BatchedPolicy(arch)
        g = torch.Generator().manual_seed(0)
        w = torch.randn(9, arch.n_params, generator=g) * 0.05
        x = torch.randn(9, 1, 348, generator=g)
        full = policy.forward(w, x)
        for k in range(9):
            assert torch.equal(policy.forward(w[k : k + 1], x[k : k + 1]), full[k : k + 1])
    finally:
        torch.set_num_threads(before)


@pytest.mark.parametrize("name", ["atari-large", "nature-dqn", "conv-small", "conv-tiny"])
def test_uint8_images_give_the_bits_of_obs_to_input(name):
    """The first conv gathers raw uint8 patches and scales them after: the same quotients, so the same outputs."""
    arch = build_architecture(name, (84, 84, 4), 18 if name in ("atari-large", "nature-dqn") else 2)
    policy, rng = BatchedPolicy(arch), np.random.default_rng(3)
    for k, m in [(1, 1), (3, 2)]:
        w = torch.from_numpy((rng.standard_normal((k, arch.n_params)) * 0.05).astype(np.float32))
        frames = rng.integers(0, 256, (k, m, 84, 84, 4), dtype=np.uint8)
        scaled = policy(w, obs_to_input(frames))
        assert torch.equal(policy(w, torch.from_numpy(frames)), scaled)
        assert torch.equal(policy(w, torch.from_numpy(np.ascontiguousarray(frames.transpose(0, 1, 4, 2, 3)).transpose(0, 1, 3, 4, 2))), scaled)  # planes
        assert not torch.equal(policy(w, torch.from_numpy(255 - frames)), scaled)  # the check can fail


# --- the background forward (Image Hard Maze): the dense forward's bits, from the touched windows only ---------


def _same_padded_conv() -> Architecture:
    """Overlapping SAME-padded windows (5x5, stride 3) and a conv after the first: the general case."""
    layers = (Layer("conv", 4, "relu", kernel=5, stride=3, padding="same"), Layer("conv", 4, "relu", kernel=3, stride=2,
              padding="valid"), Layer("dense", 2, "linear"))
    return Architecture("same-test", (84, 84, 4), layers, output="continuous")


@pytest.mark.parametrize("arch", [conv_tiny(), build_architecture("conv-small", (84, 84, 4), 2), _same_padded_conv()],
                         ids=lambda a: a.name)
@pytest.mark.parametrize("vector", [False, True], ids=["matrix", "vector"])
def test_background_forward_is_the_dense_forward_bit_for_bit(arch, vector):
    from deepga_cli.envs.maze import MazeSlots

    n = 6
    slots = MazeSlots("image-hard-maze", n)
    dense, sparse = BatchedPolicy(arch), BackgroundPolicy(arch, slots.background)
    assert sparse.least_rows()  # else every call below would run dense: nothing tested
    gen = torch.Generator().manual_seed(4)
    w = torch.randn(n, arch.n_params, generator=gen) * 0.05
    base = sparse.base(w)
    kept = base.clone()
    rng = np.random.default_rng(5)
    obs = slots.reset_slots(np.arange(n), np.zeros(n, np.int64))
    with torch.inference_mode():
        for t in range(9):
            if t == 5:  # fresh episodes (zero frames again) beside running ones
                slots.reset_slots(np.array([4, 1]), np.zeros(2, np.int64))
                obs = slots._observations()
            x = torch.from_numpy(obs)
            fg = slots.foreground(np.arange(n))
            want = dense.act(w, x.view(n, 1, 84, 84, 4), vector=vector)
            assert torch.equal(sparse.act(w, x.view(n, 1, 84, 84, 4), vector=vector, foreground=fg, base=base), want)
            assert torch.equal(sparse.act(w, x.view(n, 1, 84, 84, 4), vector=vector, foreground=fg), want)  # base computed
            # three individuals with two observations each (episodes sharing a row), and one alone
            pairs = dense.act(w[:3], x.view(3, 2, 84, 84, 4), vector=vector)
            assert torch.equal(sparse.act(w[:3], x.view(3, 2, 84, 84, 4), vector=vector, foreground=fg, base=base[:3]),
                               pairs)
            i, *box = fg
            one = [b[i == 2] for b in box]
            got = sparse.act(w[2:3], x[2:3].view(1, 1, 84, 84, 4), vector=vector, foreground=(i[i == 2] * 0, *one),
                             base=base[2:3])
            assert torch.equal(got, want[2:3])
            obs, *_ = slots.step(rng.uniform(-0.7, 0.7, (n, 2)))
    assert torch.equal(base, kept)  # the caller's base is never written
    # Both paths ran: a call runs dense while one of its observations still holds a zero frame (all the maze's
    # windows differ then), i.e. in steps 0-2 and, for calls with slot 1 or 4, in steps 5-7.
    assert sparse.counts == {"touched": 3 * 4 + 3 * 1, "dense": 3 * 4 + 3 * 3}


def test_background_policy_errors():
    arch = conv_tiny()
    with pytest.raises(ConfigError, match="uint8 of shape"):
        BackgroundPolicy(arch, np.zeros((84, 84, 3), np.uint8))
    with pytest.raises(ConfigError, match="first conv"):
        BackgroundPolicy(mlp(), np.zeros((376,), np.uint8))
    policy = BackgroundPolicy(arch, np.zeros((84, 84, 4), np.uint8))
    with pytest.raises(ConfigError, match="base for 2 individuals"):
        policy.forward(torch.zeros(2, arch.n_params), torch.zeros(2, 1, 84, 84, 4, dtype=torch.uint8),
                       foreground=(np.array([0, 1]), *(np.array([v, v]) for v in (10, 10, 14, 14))),
                       base=torch.zeros(2, 3))


def test_kept_padded_inputs_never_carry_one_forward_into_the_next():
    """Padded conv inputs are kept per thread and shape; only their inside is written. A forward must give
    the bits of a fresh buffer whatever ran before it (saturated frames, other weights), in or outside
    inference mode."""
    from deepga_cli.policies import torch_net

    arch = atari_large()
    policy = BatchedPolicy(arch)
    rng = np.random.default_rng(7)
    w = torch.from_numpy(np.stack([random_theta(arch, rng) for _ in range(2)]))
    x = torch.from_numpy((random_obs(arch, rng, 2, 1) * 255).astype(np.uint8))
    torch_net._PADDED.__dict__.clear()  # this thread's kept buffers: none
    fresh = policy.forward(w, x, vector=True)
    with torch.inference_mode():  # a buffer made here must still take writes outside inference mode
        policy.forward(w * 3, torch.full_like(x, 255), vector=True)
    assert torch.equal(policy.forward(w, x, vector=True), fresh)
    kept = torch_net._PADDED.buffers
    assert kept and all(b[:, :1].abs().sum() == 0 for b in kept.values())  # the top border of every pad: zeros
    want = np.array([ref_forward(arch, w[k].numpy(), x[k, 0].numpy().astype(np.float32) / 255) for k in range(2)])
    np.testing.assert_allclose(fresh[:, 0].numpy(), want, rtol=1e-4, atol=1e-5)


# --- weight rows in transparent huge pages (where the bytes lie, never a value) ----------------------------------


def test_huge_page_rows_are_zeroed_writable_aligned_and_asked_for(monkeypatch):
    import mmap
    import types

    from deepga_cli.policies import hugepages

    a = hugepages.zeros((3, 1 << 20))  # 12 MiB
    assert a.shape == (3, 1 << 20) and a.dtype == np.float32 and a.flags["C_CONTIGUOUS"] and a.flags["WRITEABLE"]
    assert not a.any()
    a[1, 5] = 2.5
    assert a.sum() == 2.5 and torch.from_numpy(a)[1, 5] == 2.5  # torch sees the same bytes, no copy
    small = hugepages.zeros((10,))  # under one huge page: an ordinary array
    assert small.shape == (10,) and not small.any()
    if getattr(mmap, "MADV_HUGEPAGE", None) is None:
        return  # not Linux: np.zeros, nothing was asked
    assert a.ctypes.data % hugepages.HUGE_PAGE == 0
    asked = []

    class Recording(mmap.mmap):  # the real mapping, recording the advice it is given
        def madvise(self, *args):
            asked.append((self, args))
            return super().madvise(*args)

    fake = types.SimpleNamespace(mmap=Recording, MADV_HUGEPAGE=mmap.MADV_HUGEPAGE, MAP_PRIVATE=mmap.MAP_PRIVATE,
                                 MAP_ANONYMOUS=mmap.MAP_ANONYMOUS)
    monkeypatch.setattr(hugepages, "mmap", fake)
    b = hugepages.zeros((3, 1 << 20))
    assert [args for _, args in asked] == [(mmap.MADV_HUGEPAGE,)]  # the whole mapping, huge pages asked for
    (region, _), = asked
    start = np.frombuffer(region, dtype=np.uint8).ctypes.data
    assert start <= b.ctypes.data and b.ctypes.data + b.nbytes <= start + len(region)  # that mapping backs the array
    hugepages.zeros((10,))
    assert len(asked) == 1  # a small array asks for nothing


def test_the_forward_gives_the_same_bits_from_huge_page_rows():
    from deepga_cli.policies import hugepages

    arch = nature_dqn(n_outputs=6)
    policy = BatchedPolicy(arch)
    gen = torch.Generator().manual_seed(3)
    plain = torch.randn(2, arch.n_params, generator=gen) * 0.05
    huge = torch.from_numpy(hugepages.zeros((2, arch.n_params)))
    huge.copy_(plain)
    x = torch.randint(0, 256, (2, 1, *arch.input_shape), generator=gen, dtype=torch.uint8)
    with torch.inference_mode():
        for vector in (True, False):
            assert torch.equal(policy(plain, x, vector=vector), policy(huge, x, vector=vector))
