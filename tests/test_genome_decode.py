"""Decode is one pure function: every implementation gives the same bytes, and they are the spec's.

Bytes are compared as ``.view(np.uint32)`` so that -0.0 != +0.0 and NaN payloads would count.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from deepga_cli.errors import DgaSeedRangeError
from deepga_cli.genome.decode import ParentCache, decode, decode_naive, decode_torch, init_params, mutate
from deepga_cli.genome.genome import Genome, f32
from deepga_cli.genome.noise import NoiseSpec, NoiseTable
from deepga_cli.policies.registry import atari_large, mlp

PREFIX = NoiseSpec(length=1 << 23)
SMALL = mlp((8,), 3, hidden=(16,))  # 195 params: one block
MID = mlp((100,), 7, hidden=(300, 300))  # 122,707 params: 3.7 blocks, so threads split it unevenly
MID_NORMC = mlp((100,), 7, hidden=(300, 300), init="normc", output="continuous")


@pytest.fixture(scope="session")
def table(tmp_path_factory):
    return NoiseTable.open(PREFIX, cache_dir=tmp_path_factory.getbasetemp() / "deepga-cache")


def bits(a) -> list:
    a = a.detach().cpu().numpy() if isinstance(a, torch.Tensor) else np.asarray(a)
    assert a.dtype == np.float32
    return a.view(np.uint32)


def same(a, b) -> bool:
    return np.array_equal(bits(a), bits(b))


def genomes(n_params: int, table_len: int) -> dict[str, Genome]:
    rng = np.random.default_rng(7)
    hi = table_len - n_params
    many = tuple(int(x) for x in rng.integers(0, hi + 1, 40))
    return {
        "no mutations": Genome(12_345),
        "one": Genome(0, (hi,), (0.002,)),  # the last valid window
        "mixed sigmas": Genome(99, many[:7], (0.005, 0.005, 0.002, 0.1, 0.002, -0.01, 1e-3)),
        "forty": Genome(hi, many, tuple(float(s) for s in rng.choice([0.002, 0.005, 0.02], 40))),
    }


# --- an independent decoder, written from formats/dga.md "Decoding" and "Architecture" ----------


def spec_decode(arch_json: dict, seeds: list[int], sigmas: list[float], T: np.ndarray) -> np.ndarray:
    """theta0 from the window at seeds[0], scaled per tensor; then theta + float32(sigma * window)."""
    shapes, stds = [], []  # weight shape then bias shape per layer, in order
    layers = arch_json["layers"]
    if len(arch_json["input"]) == 3:
        h, w, c = arch_json["input"]
    else:
        h = w = None
        (c,) = arch_json["input"]
    flat_in = None
    for i, layer in enumerate(layers):
        std = arch_json["std_out"] if i == len(layers) - 1 else arch_json["std_hidden"]
        if layer["kind"] == "conv":
            k, s = layer["kernel"], layer["stride"]
            shapes.append((k, k, c, layer["units"]))
            if layer["padding"] == "same":
                h, w = math.ceil(h / s), math.ceil(w / s)
            else:
                h, w = (h - k) // s + 1, (w - k) // s + 1
            c = layer["units"]
        else:
            flat_in = (h * w * c if h is not None else c) if flat_in is None else c
            shapes.append((flat_in, layer["units"]))
            c = layer["units"]
        shapes.append((layer["units"],))
        stds += [std, 0.0]
    n = sum(math.prod(s) for s in shapes)
    window = T[seeds[0] : seeds[0] + n]
    theta = np.zeros(n, dtype=np.float32)
    pos = 0
    for shape, std in zip(shapes, stds):
        size = math.prod(shape)
        if std > 0:
            fan_in = math.prod(shape[:-1])
            src = window[pos : pos + size]
            if arch_json["init"] == "scaled":
                theta[pos : pos + size] = src * np.float32(std / math.sqrt(fan_in))
            else:  # normc: columns of the (fan_in, out) view, norm summed in float64 in index order
                cols = src.reshape(fan_in, -1)
                sq = np.zeros(cols.shape[1], dtype=np.float64)
                for row in cols:
                    sq += row.astype(np.float64) ** 2
                theta[pos : pos + size] = (cols * (std / np.sqrt(sq)).astype(np.float32)).ravel()
        pos += size
    for o, s in zip(seeds[1:], sigmas):
        product = (np.float32(s) * T[o : o + n]).astype(np.float32)  # rounded to float32 ...
        theta = (theta + product).astype(np.float32)  # ... before the add
    return theta


# --- tests ------------------------------------------------------------------------------


@pytest.mark.parametrize("arch", [SMALL, MID, MID_NORMC], ids=["small", "mid", "mid-normc"])
def test_all_decoders_agree_bit_for_bit(table, arch):
    for name, g in genomes(arch.n_params, len(table)).items():
        ref = decode_naive(g, arch, table)
        assert ref.dtype == np.float32 and ref.shape == (arch.n_params,)
        for threads in (1, 2, 3, 5):
            assert same(decode(g, arch, table, threads=threads), ref), (name, threads)
        assert same(decode_torch(g, arch, table), ref), name


@pytest.mark.parametrize("arch", [SMALL, MID, MID_NORMC], ids=["small", "mid", "mid-normc"])
def test_decode_equals_the_spec_formulas(table, arch):
    for name, g in genomes(arch.n_params, len(table)).items():
        expected = spec_decode(arch.to_json(), [g.init, *g.offsets], list(g.sigmas), table.data)
        assert same(decode(g, arch, table), expected), name


def test_atari_large_decoders_agree_and_match_the_spec(table):
    arch = atari_large(n_outputs=18)
    g = Genome(4_000_000, (0, len(table) - arch.n_params, 1_234_567), (0.002, 0.005, 0.002))
    ref = decode(g, arch, table)
    assert same(decode_naive(g, arch, table), ref)
    for threads in (1, 3, 5):  # 62 blocks: uneven spans per thread
        assert same(decode(g, arch, table, threads=threads), ref), threads
    assert same(decode_torch(g, arch, table), ref)
    assert same(spec_decode(arch.to_json(), [g.init, *g.offsets], list(g.sigmas), table.data), ref)


def test_normc_init_of_a_large_fan_in_matches_the_spec(table):
    # fan_in 7,744 (the Atari fc layer): the float64 norm is summed in row order (formats/dga.md).
    arch = atari_large(n_outputs=18, init="normc")
    expected = spec_decode(arch.to_json(), [321], [], table.data)
    assert same(init_params(arch, table, 321), expected)


def test_init_scales_weights_and_zeroes_biases(table):
    theta = init_params(SMALL, table, 1000)
    w = table.data[1000 : 1000 + SMALL.n_params]
    for t in SMALL.tensors():
        got = theta[t.offset : t.offset + t.size]
        if t.init == "zeros":
            assert bits(got).tolist() == [0] * t.size  # +0.0, not -0.0
        else:
            scale = np.float32(t.std / math.sqrt(t.fan_in))
            assert same(got, w[t.offset : t.offset + t.size] * scale)


def test_normc_columns_have_the_std_as_norm(table):
    theta = init_params(MID_NORMC, table, 5)
    for t in MID_NORMC.tensors()[::2]:
        cols = theta[t.offset : t.offset + t.size].reshape(t.fan_in, -1).astype(np.float64)
        np.testing.assert_allclose(np.linalg.norm(cols, axis=0), t.std, rtol=1e-5)


def test_product_is_rounded_before_the_add(table):
    # A fused multiply-add rounds once; the format rounds the product, then the sum.
    g = Genome(11, (2_000_000,), (0.002,))
    theta0 = init_params(MID, table, g.init)
    eps = table.data[2_000_000 : 2_000_000 + MID.n_params]
    sigma = np.float32(g.sigmas[0])
    fused = (theta0.astype(np.float64) + np.float64(sigma) * eps.astype(np.float64)).astype(np.float32)
    two_roundings = np.add(theta0, np.multiply(sigma, eps, dtype=np.float32), dtype=np.float32)
    got = decode(g, MID, table)
    assert same(got, two_roundings)
    differs = int((bits(fused) != bits(got)).sum())
    assert 0 < differs < MID.n_params // 10, differs  # a few percent of elements


def test_sigmas_are_float32(table):
    # A genome stores the float32 of its sigma: 0.002 and float32(0.002) are the same genome.
    a, b = Genome(3, (9,), (0.002,)), Genome(3, (9,), (f32(0.002),))
    assert a == b and hash(a) == hash(b) and a.digest() == b.digest()
    assert same(decode(a, SMALL, table), decode(b, SMALL, table))


def test_decode_is_pure(table):
    g = genomes(MID.n_params, len(table))["mixed sigmas"]
    first = decode(g, MID, table)
    first_copy = first.copy()
    second = decode(g, MID, table)
    assert first is not second and same(first, second) and same(first, first_copy)


def test_mutate_is_one_step_of_decode(table):
    g = genomes(MID.n_params, len(table))["forty"]
    parent = decode(g.parent, MID, table)
    child = mutate(parent, g.offsets[-1], g.sigmas[-1], table)
    assert same(child, decode(g, MID, table))
    out = np.empty_like(parent)
    assert mutate(parent, g.offsets[-1], g.sigmas[-1], table, out=out) is out and same(out, child)


def test_mutate_of_a_large_net_in_every_way(table):
    # 4M floats: many mutate blocks and a partial last one; into a fresh array, into `out`, in place.
    arch = atari_large(n_outputs=18)
    g = Genome(7, (3_000_000, 1_000), (0.005, -0.002))
    parent = decode(g.parent, arch, table)
    expected = decode(g, arch, table)
    assert same(mutate(parent, 1_000, -0.002, table), expected)
    out = np.empty_like(parent)
    assert same(mutate(parent, 1_000, -0.002, table, out=out), expected)
    inplace = parent.copy()
    assert mutate(inplace, 1_000, -0.002, table, out=inplace) is inplace and same(inplace, expected)
    assert same(parent, decode(g.parent, arch, table))  # the parent is untouched


def test_parent_cache_offspring_equals_full_decode(table):
    cache = ParentCache(MID, table, capacity=4)
    parent = genomes(MID.n_params, len(table))["mixed sigmas"]
    cache.keep_only([parent])
    assert cache.full_decodes == 1 and parent in cache
    for i, (o, s) in enumerate([(5, 0.002), (len(table) - MID.n_params, 0.005), (77, -0.01)]):
        child = parent.child(o, s)
        assert same(cache.get(child), decode(child, MID, table))
        out = np.full(MID.n_params, np.nan, dtype=np.float32)
        assert cache.get(child, out=out) is out and same(out, decode(child, MID, table))
    assert cache.full_decodes == 1  # every child came from the cached parent with one add
    grandchild = parent.child(5, 0.002).child(6, 0.002)
    assert same(cache.get(grandchild), decode(grandchild, MID, table))
    assert cache.full_decodes == 2


def test_parent_cache_keeps_and_evicts(table):
    cache = ParentCache(SMALL, table, capacity=2)
    gs = [Genome(i) for i in range(3)]
    for g in gs:
        cache.get(g, keep=True)
    assert gs[0] not in cache and gs[1] in cache and gs[2] in cache
    kept = cache.get(gs[1])
    kept_copy = kept.copy()
    cache.get(gs[1].child(4, 0.1), out=np.empty(SMALL.n_params, np.float32))
    assert same(kept, kept_copy)  # decoding a child into `out` leaves the cached parent alone


def test_seed_out_of_range_is_refused(table):
    limit = len(table) - MID.n_params
    for g in (Genome(limit + 1), Genome(0, (limit + 1,), (0.1,)), Genome(0, (-1,), (0.1,))):
        for fn in (decode, decode_naive, decode_torch):
            with pytest.raises(DgaSeedRangeError, match=r"out of range: offsets must be in \[0, 8,265,901\]"):
                fn(g, MID, table)
    tiny = NoiseTable.in_memory(NoiseSpec(length=1000))
    with pytest.raises(DgaSeedRangeError, match="122,707 parameters but the noise table only 1,000"):
        decode(Genome(0), MID, tiny)
    with pytest.raises(DgaSeedRangeError, match="seed offset -1 is out of range"):
        decode(Genome(-1), SMALL, table)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_decode_gives_the_same_bytes(table):
    arch = atari_large(n_outputs=18)
    noise = torch.from_numpy(np.array(table.data)).to("cuda")
    for g in genomes(arch.n_params, len(table)).values():
        got = decode_torch(g, arch, table, noise=noise, device="cuda")
        assert got.device.type == "cuda"
        assert same(got, decode(g, arch, table))
