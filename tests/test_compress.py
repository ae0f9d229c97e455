"""Derived genomes, the Rice code and `compact.compress` (formats/dga.md: Derived genomes, Compact form)."""

from __future__ import annotations

import hashlib
import importlib.util
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from deepga_cli import errors
from deepga_cli.genome import compact, derived, dga, encoding
from deepga_cli.genome.decode import decode
from deepga_cli.genome.genome import Genome
from deepga_cli.genome.noise import GENERATOR, NoiseIdentity, NoiseSpec, NoiseTable
from deepga_cli.policies.registry import atari_large, mlp

ROOT = Path(__file__).resolve().parents[1]
ARCH = mlp((8,), 3, hidden=(16,))  # 195 parameters
ENV = {"id": "LunarLander-v3", "profile": "deepga-v1"}
SLOW = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def table(noise_cache):
    return NoiseTable.open(NoiseSpec(length=1 << 22), cache_dir=noise_cache)


def chain_by_hand(init: int, children, modulus: int) -> list[int]:
    """The spec's chain, written independently of deepga_cli.genome.derived."""
    ident = hashlib.sha256(b"deepga-derived-v1" + init.to_bytes(8, "little") + modulus.to_bytes(8, "little")).digest()
    out = []
    for j in children:
        ident = hashlib.sha256(ident + j.to_bytes(4, "little")).digest()
        out.append(int.from_bytes(ident[:8], "little") % modulus)
    return out


def derive(init: int, children, modulus: int, sigma: float = 0.002) -> Genome:
    g = Genome.derived_root(init)
    for j in children:
        g = g.derived_child(j, sigma, modulus)
    return g


# --- the chain and the Genome API -----------------------------------------------------


@given(st.integers(0, 2**32), st.lists(st.integers(0, 2**32 - 2), max_size=20), st.integers(1, 2**33))
def test_derived_offsets_follow_the_hand_computed_chain(init, children, modulus):
    g = derive(init, children, modulus)
    assert list(g.offsets) == chain_by_hand(init, children, modulus) == list(derived.offsets(init, children, modulus))
    assert all(0 <= o < modulus for o in g.offsets) and g.children == tuple(children)


def test_a_derived_genome_equals_its_plain_form():
    g = derive(7, (0, 3, 1), 1000)
    plain = Genome(7, g.offsets, g.sigmas)
    assert g == plain and hash(g) == hash(plain) and g.digest() == plain.digest()
    assert plain.children is None and {g: 1}[plain] == 1


def test_parent_child_and_sibling_rules():
    g = derive(7, (0, 3, 1), 1000)
    assert g.parent.children == (0, 3) and g.parent == derive(7, (0, 3), 1000)
    assert g.parent.parent.parent.children == () and g.parent.parent.parent.parent is None
    assert g.child(5, 0.1).children is None  # a plain mutation ends the derived lineage
    siblings = {g.derived_child(j, 0.002, 1000).offsets[-1] for j in range(50)}
    assert len(siblings) > 45  # distinct children of one parent land (almost always) on distinct offsets
    with pytest.raises(ValueError, match="start the lineage with Genome.derived_root"):
        Genome(7).derived_child(0, 0.002, 1000)
    for bad in (-1, 2**32 - 1, True, 3.0):
        with pytest.raises(ValueError, match="child index must be"):
            g.derived_child(bad, 0.002, 1000)
    with pytest.raises(ValueError, match="one child index per mutation"):
        Genome(7, (1,), (0.1,), children=())


def test_the_lineage_is_remembered_per_modulus():
    a = derive(7, (0, 3), 1000)
    b = Genome(7, a.offsets, a.sigmas, a.children)  # rebuilt: no cache
    assert a.derived_child(9, 0.1, 1000).offsets == b.derived_child(9, 0.1, 1000).offsets
    other = a.derived_child(9, 0.1, 999)  # another modulus: the lineage is recomputed, not mixed
    assert other.offsets[-1] == chain_by_hand(7, [0, 3, 9], 999)[-1]


# --- the Rice code ---------------------------------------------------------------------


@given(st.lists(st.integers(0, 2**32 - 2), max_size=40), st.integers(0, 31))
def test_rice_round_trip(values, k):
    if encoding.rice_bits(values, k) > 1 << 16:
        return  # a small K with huge values: a long unary part, not worth building here
    data = encoding.rice_encode(values, k)
    assert len(data) == -(-encoding.rice_bits(values, k) // 8)
    assert encoding.rice_decode(data, k, len(values)) == values


@given(st.lists(st.integers(0, 5000), max_size=60))
def test_rice_best_k_is_the_smallest(values):
    k = encoding.rice_best_k(values)
    sizes = [encoding.rice_bits(values, j) for j in range(32)]
    assert sizes[k] == min(sizes) and sizes.index(min(sizes)) == k
    width = max([1] + [v.bit_length() for v in values])
    assert sizes[k] <= len(values) * (width + 1)  # at most a bit per index above the fixed width


# --- compress ----------------------------------------------------------------------------

sigmas = st.sampled_from([0.002, 0.005, 1e-05, 0.1, 1.0, 3.0e-8])


@st.composite
def genome_files(draw, table_length: int = 1 << 22):
    """Any valid genome file on the 2^22 table: plain or derived, any sigmas, meta and obs_norm or not."""
    modulus = derived.modulus(table_length, ARCH.n_params)
    init = draw(st.integers(0, modulus - 1))
    n = draw(st.integers(0, 12))
    ss = [draw(sigmas) for _ in range(n)]
    if draw(st.booleans()):
        g = Genome.derived_root(init)
        for s in ss:
            g = g.derived_child(draw(st.integers(0, 2**32 - 2) | st.integers(0, 60)), s, modulus)
    else:
        g = Genome(init, tuple(draw(st.integers(0, modulus - 1)) for _ in range(n)), tuple(ss))
    noise = NoiseIdentity(GENERATOR, 123, table_length, "24220fe012fa2445710ee157276667e5f564872137ec6132c57cdfcaebb4faba")
    meta = draw(st.dictionaries(st.text(max_size=5), st.integers() | st.text(max_size=8), max_size=3))
    obs = {}
    if draw(st.booleans()):
        obs = {"obs_mean": np.linspace(-1, 1, 8), "obs_std": np.full(8, 0.5)}
    return dga.GenomeFile(g, noise, ARCH, ENV, meta=meta, **obs)


@SLOW
@given(genome_files(), st.booleans())
def test_compress_round_trips_every_valid_genome(gf, strip_meta):
    data = compact.compress(gf, strip_meta)
    back = dga.loads(data)
    assert back.genome == gf.genome and back.genome.children == gf.genome.children
    assert (back.noise, back.arch, back.env) == (gf.noise, gf.arch, gf.env)
    assert back.meta == ({} if strip_meta else gf.meta)
    assert (back.obs_mean is None) == (gf.obs_mean is None)
    assert len(data) <= len(dga.dumps_genome(gf))
    assert compact.compress(back, strip_meta) == data  # canonical: compressing twice changes nothing


def test_check_lossless_on_a_table(table):
    for g in (Genome(5, (1, 2, 3), (0.002, 0.005, 0.002)), derive(5, (0, 9, 300), len(table) - ARCH.n_params + 1)):
        gf = dga.GenomeFile(g, table.identity, ARCH, ENV, meta={"run_id": "x"})
        sha = compact.check_lossless(gf, compact.compress(gf, strip_meta=True), table)
        theta = decode(g, ARCH, table)
        assert sha == hashlib.sha256(theta.astype("<f4").tobytes()).hexdigest()


def test_check_lossless_refuses_another_table_and_another_genome(table, tmp_path):
    gf = dga.GenomeFile(Genome(5, (1,), (0.002,)), table.identity, ARCH, ENV)
    other = NoiseTable.open(NoiseSpec(length=5000), cache_dir=tmp_path)
    with pytest.raises(errors.NoiseTableMismatchError):
        compact.check_lossless(gf, compact.compress(gf), other)
    wrong = compact.compress(dga.GenomeFile(Genome(5, (2,), (0.002,)), table.identity, ARCH, ENV))
    with pytest.raises(errors.DgaError, match="this is a bug in deepga"):
        compact.check_lossless(gf, wrong, table)


def test_compress_uses_the_minimal_seed_width_and_d1():
    noise = NoiseIdentity(GENERATOR, 123, 250_000_000, "a" * 64)
    gf = dga.GenomeFile(Genome(5, (1, 2**20 - 1), (0.002, 0.002)), noise, ARCH, ENV)
    data = compact.compress(gf)
    assert data[11] == 1 and encoding.stream_dictionary(data[16:]) == encoding.D1_ID
    assert dga.loads(data).genome == gf.genome  # reads back: the reader supplies D1
    assert b'"bits:20"' in encoding.canonical_json(_header(data))


def _header(data: bytes) -> dict:
    import json
    import zlib

    d = zlib.decompressobj(zdict=encoding.D1)
    hlen = struct.unpack_from("<I", data, 12)[0]
    return json.loads(d.decompress(data[16 : 16 + hlen]) + d.flush())


def test_writer_refuses_a_derived_genome_for_another_table_or_net():
    g = derive(5, (0, 1), derived.modulus(1 << 22, ARCH.n_params))
    noise = NoiseIdentity(GENERATOR, 123, 1 << 23, "a" * 64)  # a longer table: another modulus
    with pytest.raises(ValueError, match="derived for another table or network"):
        dga.dumps_genome(dga.GenomeFile(g, noise, ARCH, ENV))


# --- the targets of the issue, on the paper's table (sizes only: no table needed) ----------


def _benchmark():
    spec = importlib.util.spec_from_file_location("compression", ROOT / "benchmarks" / "compression.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_ratio_targets_for_atari_large_after_1000_generations():
    bench = _benchmark()
    arch, rng = atari_large(), np.random.default_rng(1)
    modulus = derived.modulus(250_000_000, arch.n_params)
    weights = 4 * arch.n_params
    plain = Genome(int(rng.integers(modulus)), tuple(int(o) for o in rng.integers(modulus, size=1000)), (0.002,) * 1000)
    children = bench.child_indices(rng, 1000, 1000, 20, elite_share=0.05)
    assert max(children) > 1000  # a long-lived parent's index: what fixed-width codes pay for
    for g, target in ((plain, 4_000), (derive(plain.init, children, modulus), 10_000)):
        gf = dga.GenomeFile(g, bench.PAPER, arch, bench.ENV, meta=bench.META)
        assert weights / len(compact.compress(gf)) >= target
        assert weights / len(compact.compress(gf, strip_meta=True)) >= target


def test_population_keeps_child_indices_for_resume():
    noise = NoiseIdentity(GENERATOR, 123, 1 << 22, "a" * 64)
    modulus = derived.modulus(noise.length, ARCH.n_params)
    a = derive(3, (0, 1), modulus)
    pop = (a, a.derived_child(0, 0.002, modulus), a.derived_child(1, 0.002, modulus), a.child(9, 0.1), Genome(3),
           Genome.derived_root(3), a)
    back = dga.loads(dga.dumps_population(dga.PopulationFile(pop, noise, ARCH, ENV)))
    assert back.genomes == pop and [g.children for g in back.genomes] == [g.children for g in pop]
    resumed = back.genomes[1].derived_child(4, 0.002, modulus)
    assert resumed.offsets == derive(3, (0, 1, 0, 4), modulus).offsets
