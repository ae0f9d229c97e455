"""Golden files built byte by byte: valid files no writer produces, and one bad file per MUST-reject rule.

`good(noise)` gives valid files that pin reader rules a canonical writer never
exercises (a sigma decimal that rounds differently directly to float32 and
through float64; a population with a -0.0 root sigma, `node_child` but no
derived member, and an unused node whose offset is past the table).
`bad(noise)` gives, per rule of formats/dga.md, a file breaking it and the
error the spec names; the `order-*` files break two rules and must raise the
one checked first ("Implementing a reader"). Everything is a literal, so the
bytes never change; make_vectors.py writes them and lists them in vectors.json.
"""

from __future__ import annotations

import hashlib
import json
import struct
import zlib

import numpy as np

from deepga_cli.genome import derived, dga, encoding
from deepga_cli.genome.genome import Genome
from deepga_cli.policies.registry import mlp

MLP = mlp((8,), 4, output="argmax", hidden=(16,))  # 212 parameters, as in make_vectors.py
ENV = {"id": "LunarLander-v3", "profile": "deepga-v1"}
NO = 0xFFFFFFFF  # no parent / not derived


def craft(header, body: bytes = b"", *, kind: int = 1, flags: int = 0, version: int = 1, magic: bytes = dga.MAGIC,
          hlen: int | None = None, checksum: bytes | None = None) -> bytes:
    """A file from its parts; `header` is an object (written canonically) or the stored bytes."""
    raw = header if isinstance(header, bytes) else encoding.canonical_json(header)
    out = struct.pack("<8sHBBI", magic, version, kind, flags, len(raw) if hlen is None else hlen) + raw + body
    return out + (hashlib.sha256(out).digest() if checksum is None else checksum)


def split(data: bytes) -> tuple[dict, bytes]:
    """Header object and body of a file whose header is not deflated."""
    hlen = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[16 : 16 + hlen]), data[16 + hlen : -32]


def edit(header: dict, **changes) -> dict:
    h = json.loads(json.dumps(header))
    h.update(changes)
    return h


def without(d: dict, *keys) -> dict:
    return {k: v for k, v in d.items() if k not in keys}


def text(header: dict, old: str, new: str) -> bytes:
    """The canonical header with one piece of its text replaced (for what JSON objects cannot say)."""
    raw = encoding.canonical_json(header).decode()
    assert old in raw, old
    return raw.replace(old, new, 1).encode()


def _derived(init: int, children, sigma: float, modulus: int) -> Genome:
    g = Genome.derived_root(init)
    for j in children:
        g = g.derived_child(j, sigma, modulus)
    return g


def _arrays(*arrays) -> bytes:
    return b"".join(np.asarray(a, dtype=dt).tobytes() for a, dt in arrays)


def good(noise) -> dict[str, bytes]:
    """Valid files that a canonical writer does not produce."""
    g = dga.dumps_genome(dga.GenomeFile(Genome(100, (1, 2), (0.5, 0.5)), noise, MLP, ENV))
    h, body = split(g)
    # 1.0000000596046447755 lies just above the midpoint 1 + 2^-24 of the float32s 1 and 1 + 2^-23: directly
    # it rounds up, but its nearest float64 is the midpoint itself, which rounds (to even) to 1.0. dga.md: 1.0.
    double = craft(text(h, '"sigmas":[[2,0.5]]', '"sigmas":[[1,1.0000000596046447755],[1,0.5]]'), body)
    pop = dga.dumps_population(dga.PopulationFile((Genome(1).child(2, 0.1), Genome(1)), noise, MLP, ENV),
                               deflate=False)
    ph, _ = split(pop)
    ph["arrays"] = [dict(a, shape=[3]) if a["name"] != "members" else a for a in ph["arrays"]]
    ph["arrays"].append({"name": "node_child", "dtype": "<u4", "shape": [3]})
    # nodes: 0 root (sigma -0.0), 1 its mutation, 2 an unused mutation at an offset past any table window
    loose = craft(ph, _arrays(([NO, 0, 0], "<u4"), ([1, 2, NO - 1], "<u4"), ([-0.0, 0.1, 0.2], "<f4"),
                              ([1, 0], "<u4"), ([NO, NO, NO], "<u4")), kind=2)
    return {"genome-mlp-sigma-via-float64.dga": double, "population-mlp-loose.dga": loose}


def bad(noise) -> list[tuple[str, str, str, bytes]]:
    """(file name, error the spec names, rule, bytes) for every MUST-reject rule, then error-order cases."""
    base = dga.dumps_genome(dga.GenomeFile(Genome(100, (1, 2, 3), (0.01, 0.01, 0.02)), noise, MLP, ENV))
    h, body = split(base)  # seeds bits:23, shape [4]: 12 bytes
    seeds = h["arrays"][0]
    arch = h["arch"]
    layer0, layer1 = arch["layers"][0], arch["layers"][1]
    obs = dga.dumps_genome(dga.GenomeFile(Genome(100, (1,), (0.01,)), noise, MLP, ENV,
                                          obs_mean=np.zeros(8), obs_std=np.ones(8)))
    oh, ob = split(obs)  # arrays seeds (6 bytes), obs_mean, obs_std (64 bytes each)
    o_seeds, o_mean, o_std = oh["arrays"]
    modulus = derived.modulus(noise.length, MLP.n_params)
    dg = _derived(100, (0, 5, 2), 0.01, modulus)
    dh, db = split(dga.dumps_genome(dga.GenomeFile(dg, noise, MLP, ENV)))  # seeds 3 bytes, children rice:1 2 bytes
    d_seeds, d_kids = dh["arrays"]
    pop = dga.dumps_population(dga.PopulationFile((Genome(1).child(2, 0.1), Genome(1)), noise, MLP, ENV),
                               deflate=False)
    ph, pb = split(pop)  # node_parent, node_offset, node_sigma [2] each, members [2]

    def nodes(parent=(NO, 0), offset=(1, 2), sigma=(0.0, 0.1), members=(1, 0)) -> bytes:
        return _arrays((parent, "<u4"), (offset, "<u4"), (sigma, "<f4"), (members, "<u4"))

    # A derived population: node 0 a derived root at 100, node 1 its child 4, member node 1.
    kid = _derived(100, (4,), 0.01, modulus)
    dph, _ = split(dga.dumps_population(dga.PopulationFile((kid,), noise, MLP, ENV), deflate=False))

    def derived_nodes(child, offset=None, header=dph) -> bytes:
        h2 = edit(header)
        h2["arrays"][-1]["shape"] = [len(child)]
        arrays = _arrays(([NO, 0], "<u4"), ([100, kid.offsets[0] if offset is None else offset], "<u4"),
                         ([0.0, 0.01], "<f4"), ([1], "<u4"), (child, "<u4"))
        return craft(h2, arrays, kind=2)

    rice0 = encoding.rice_encode([0, 5, 2], 0)
    too_big = encoding.rice_encode([2**31 - 1, 0, 0], 31)
    too_big = (int.from_bytes(too_big, "little") | 1).to_bytes(len(too_big), "little")  # a run of 32 ones
    other = zlib.compressobj(9, zdict=b"another dictionary")
    other = other.compress(encoding.canonical_json(h)) + other.flush()
    bomb = zlib.compress(b" " * ((1 << 20) + 1), 9)
    limit = noise.length - MLP.n_params
    H, A, B = "DgaHeaderError", "DgaArchitectureError", "DgaBodyError"
    cases = [
        # --- preamble and checksum ---
        ("truncated-below-48-bytes", "DgaTruncatedError", "a file is at least 48 bytes", base[:47]),
        ("magic", "DgaBadMagicError", "bytes 0-7 are the magic", craft(h, body, magic=b"\x89DGB\r\n\x1a\n")),
        ("version-2", "DgaUnsupportedVersionError", "version is 1", craft(h, body, version=2)),
        ("kind-3", "DgaUnknownKindError", "kind is 1 or 2", craft(h, body, kind=3)),
        ("kind-0", "DgaUnknownKindError", "kind is 1 or 2", craft(h, body, kind=0)),
        ("flags-bit-1", "DgaBadFlagsError", "flag bits 1-7 are 0", craft(h, body, flags=2)),
        ("header-len-over-1mib", "DgaHeaderTooLargeError", "H <= 1 MiB", craft(h, body, hlen=(1 << 20) + 1)),
        ("truncated-header", "DgaTruncatedError", "the file holds 16 + H + 32 bytes",
         craft(h, body, hlen=5000)[:200]),
        ("checksum-flipped-byte", "DgaChecksumError", "the last 32 bytes are the SHA-256 of the rest",
         base[:40] + bytes([base[40] ^ 1]) + base[41:]),
        ("checksum-cut-short", "DgaChecksumError", "the last 32 bytes are the SHA-256 of the rest", base[:-1]),
        # --- header: deflate, UTF-8, JSON ---
        ("deflate-corrupt", H, "a deflated header is one valid zlib stream",
         craft(b"\x78\x9c" + bytes(20), body, flags=1)),
        ("deflate-two-streams", H, "a deflated header is one zlib stream, nothing after it",
         craft(zlib.compress(encoding.canonical_json(h)) + b"xx", body, flags=1)),
        ("deflate-over-1mib", H, "a header inflates to at most 1 MiB", craft(bomb, body, flags=1)),
        ("deflate-other-dictionary", H, "the only preset dictionary is D1", craft(other, body, flags=1)),
        ("utf8-invalid", H, "the header is UTF-8", craft(text(h, '"LunarLander-v3"', '"Lunar\xff"').replace(
            "ÿ".encode(), b"\xff"), body)),
        ("json-invalid", H, "the header is JSON", craft(encoding.canonical_json(h)[:-1], body)),
        ("json-not-object", H, "the header is a JSON object", craft(b"[1,2]", body)),
        ("json-duplicate-key", H, "no object has a key twice",
         craft(text(h, '"format":"dga/1"', '"format":"dga/1","format":"dga/1"'), body)),
        ("json-lone-surrogate", H, "strings are Unicode text: no lone surrogate escape",
         craft(text(h, '"LunarLander-v3"', '"Lunar\\ud800"'), body)),
        ("json-lone-surrogate-in-key", H, "strings are Unicode text: no lone surrogate escape",
         craft(text(h, '"LunarLander-v3"', '"LunarLander-v3","\\udc00x":1'), body)),
        ("json-nan", H, "no NaN or Infinity", craft(text(h, '"sigmas":', '"meta":{"x":NaN},"sigmas":'), body)),
        ("json-number-overflow", H, "no number beyond the float64 range",
         craft(text(h, '"sigmas":', '"meta":{"x":1e400},"sigmas":'), body)),
        ("json-nesting-65", H, "values nest at most 64 levels",
         craft(text(h, '"sigmas":', '"meta":{"x":' + "[" * 63 + "]" * 63 + '},"sigmas":'), body)),
        # --- header: schema ---
        ("unknown-top-level-key", H, "no unknown top-level key", craft(edit(h, weights=[1]), body)),
        ("genome-with-state", H, "state is for populations", craft(edit(h, state={}), body)),
        ("population-with-sigmas", H, "sigmas is for genomes", craft(edit(ph, sigmas=[]), pb, kind=2)),
        ("population-with-derived", H, "derived is for genomes",
         craft(edit(ph, derived=dh["derived"]), pb, kind=2)),
        ("missing-env", H, "required keys are present", craft(without(h, "env"), body)),
        ("missing-sigmas", H, "a genome has sigmas", craft(without(h, "sigmas"), body)),
        ("format-dga-2", H, 'format is "dga/1"', craft(edit(h, format="dga/2"), body)),
        ("arrays-not-list", H, "arrays is a list", craft(edit(h, arrays={"seeds": 1}), body)),
        ("array-extra-key", H, "a declaration has exactly name, dtype, shape",
         craft(edit(h, arrays=[dict(seeds, order="C")]), body)),
        ("array-dtype-f2", H, "dtype is one of the table", craft(edit(h, arrays=[dict(seeds, dtype="<f2")]), body)),
        ("array-dtype-bits-33", H, "bits:K has 1 <= K <= 32", craft(edit(h, arrays=[dict(seeds, dtype="bits:33")]), body)),
        ("array-dtype-bits-0", H, "bits:K has 1 <= K <= 32", craft(edit(h, arrays=[dict(seeds, dtype="bits:0")]), body)),
        ("array-dtype-bits-leading-zero", H, "bits:K is written without leading zeros",
         craft(edit(h, arrays=[dict(seeds, dtype="bits:023")]), body)),
        ("array-shape-float", H, "shape entries are JSON integers (6.0 is not)",
         craft(text(h, '"shape":[4]', '"shape":[4.0]'), body)),
        ("array-shape-exponent", H, "shape entries are JSON integers (4e0 is not)",
         craft(text(h, '"shape":[4]', '"shape":[4e0]'), body)),
        ("array-shape-negative", H, "shape entries are >= 0", craft(edit(h, arrays=[dict(seeds, shape=[-4])]), body)),
        ("array-shape-65-dims", H, "a shape has at most 64 entries",
         craft(edit(h, arrays=[seeds, {"name": "x", "dtype": "<u1", "shape": [0] * 65}]), body)),
        ("array-shape-zero-next-to-huge", H, "the non-zero entries of a shape multiply to at most 2^53",
         craft(edit(h, arrays=[seeds, {"name": "x", "dtype": "<u1", "shape": [0, 2**40, 2**40]}]), body)),
        ("array-name-twice", H, "array names are unique", craft(edit(h, arrays=[seeds, seeds]), body + body)),
        ("array-name-not-string", H, "a name is a string", craft(edit(h, arrays=[dict(seeds, name=1)]), body)),
        ("noise-seed-string", H, "noise.seed is an integer", craft(edit(h, noise=dict(h["noise"], seed="123")), body)),
        ("noise-seed-2-32", H, "noise.seed < 2^32", craft(edit(h, noise=dict(h["noise"], seed=2**32)), body)),
        ("noise-length-0", H, "noise.length >= 1", craft(edit(h, noise=dict(h["noise"], length=0)), body)),
        ("noise-length-over-2-32", H, "noise.length <= 2^32",
         craft(edit(h, noise=dict(h["noise"], length=2**32 + 1)), body)),
        ("noise-sha256-uppercase", H, "noise.sha256 is 64 lowercase hex digits",
         craft(edit(h, noise=dict(h["noise"], sha256=h["noise"]["sha256"].upper())), body)),
        ("noise-extra-key", H, "noise has exactly its four keys", craft(edit(h, noise=dict(h["noise"], x=1)), body)),
        ("env-no-profile", H, "env has string id and profile", craft(edit(h, env={"id": "CartPole-v1"}), body)),
        ("meta-not-object", H, "meta is an object", craft(edit(h, meta=[1]), body)),
        ("state-not-object", H, "state is an object", craft(edit(ph, state=[1]), pb, kind=2)),
        ("obs-norm-malformed", H, "obs_norm is {mean: name, std: name}",
         craft(edit(oh, obs_norm={"mean": ["obs_mean"], "std": "obs_std"}), ob)),
        ("derived-chain", H, 'derived.chain is "deepga-derived-v1"',
         craft(edit(dh, derived=dict(dh["derived"], chain="deepga-derived-v2")), db)),
        ("derived-rice-32", H, "rice:K has K <= 31", craft(edit(dh, derived=dict(dh["derived"], code="rice:32")), db)),
        ("derived-rice-leading-zero", H, "rice:K has no leading zeros",
         craft(edit(dh, derived=dict(dh["derived"], code="rice:01")), db)),
        ("sigma-count-0", H, "a run's count is >= 1", craft(edit(h, sigmas=[[0, 0.01], [3, 0.01]]), body)),
        ("sigma-count-float", H, "a run's count is a JSON integer",
         craft(text(h, '"sigmas":[[2,0.01],[1,0.02]]', '"sigmas":[[2.0,0.01],[1,0.02]]'), body)),
        ("sigma-count-bool", H, "a run's count is a JSON integer", craft(edit(h, sigmas=[[True, 0.01], [2, 0.01]]), body)),
        ("sigma-string", H, "a sigma is a number", craft(edit(h, sigmas=[[3, "0.01"]]), body)),
        ("sigma-overflows-float32", H, "a sigma is finite as a float32", craft(edit(h, sigmas=[[3, 1e39]]), body)),
        ("sigma-run-of-three", H, "a run is [count, sigma]", craft(edit(h, sigmas=[[3, 0.01, 1]]), body)),
        ("sigma-sum-mismatch", H, "the counts sum to the number of mutations",
         craft(edit(h, sigmas=[[2, 0.01], [2, 0.02]]), body)),
        # --- architecture ---
        ("arch-not-object", A, "arch is an object", craft(edit(h, arch=[1]), body)),
        ("arch-unknown-key", A, "arch has exactly its seven keys", craft(edit(h, arch=dict(arch, dropout=0.1)), body)),
        ("arch-missing-std-out", A, "arch has exactly its seven keys", craft(edit(h, arch=without(arch, "std_out")), body)),
        ("arch-layer-kind", A, "a layer is conv or dense",
         craft(edit(h, arch=dict(arch, layers=[dict(layer0, kind="lstm"), layer1])), body)),
        ("arch-dense-missing-act", A, "a dense layer has exactly kind, units, act (no defaults)",
         craft(edit(h, arch=dict(arch, layers=[without(layer0, "act"), layer1])), body)),
        ("arch-dense-with-kernel", A, "a dense layer has exactly kind, units, act",
         craft(edit(h, arch=dict(arch, layers=[dict(layer0, kernel=3), layer1])), body)),
        ("arch-units-0", A, "units in [1, 2^20]", craft(edit(h, arch=dict(arch, layers=[dict(layer0, units=0), layer1])), body)),
        ("arch-units-float", A, "units is a JSON integer",
         craft(text(h, '"units":16', '"units":16.0'), body)),
        ("arch-std-negative", A, "std_hidden, std_out finite and >= 0", craft(edit(h, arch=dict(arch, std_hidden=-1.0)), body)),
        ("arch-input-2d", A, "input is [H, W, C] or [D]", craft(edit(h, arch=dict(arch, input=[8, 1])), body)),
        ("arch-input-0", A, "input entries >= 1", craft(edit(h, arch=dict(arch, input=[0])), body)),
        ("arch-last-layer-conv", A, "the last layer is dense",
         craft(edit(h, arch=dict(arch, input=[8, 8, 1], layers=[_conv(3, 1, "valid")])), body)),
        ("arch-conv-after-dense", A, "convs come first",
         craft(edit(h, arch=dict(arch, input=[8, 8, 1], layers=[layer0, _conv(3, 1, "valid"), layer1])), body)),
        ("arch-conv-on-vector", A, "a conv needs an image input", craft(edit(h, arch=dict(arch, layers=[_conv(3, 1, "valid"), layer1])), body)),
        ("arch-conv-missing-stride", A, "a conv layer has all six keys (no defaults)",
         craft(edit(h, arch=dict(arch, input=[8, 8, 1], layers=[without(_conv(3, 1, "valid"), "stride"), layer1])), body)),
        ("arch-conv-missing-padding", A, "a conv layer has all six keys (no defaults)",
         craft(edit(h, arch=dict(arch, input=[8, 8, 1], layers=[without(_conv(3, 1, "valid"), "padding"), layer1])), body)),
        ("arch-conv-padding-full", A, 'padding is "same" or "valid"',
         craft(edit(h, arch=dict(arch, input=[8, 8, 1], layers=[_conv(3, 1, "full"), layer1])), body)),
        ("arch-conv-kernel-65", A, "kernel and stride in [1, 64]",
         craft(edit(h, arch=dict(arch, input=[80, 80, 1], layers=[_conv(65, 1, "same"), layer1])), body)),
        ("arch-valid-input-smaller-than-kernel", A, "a valid conv leaves at least one pixel",
         craft(edit(h, arch=dict(arch, input=[2, 8, 1], layers=[_conv(3, 1, "valid"), layer1])), body)),
        ("arch-output", A, 'output is "argmax" or "continuous"', craft(edit(h, arch=dict(arch, output="softmax")), body)),
        ("arch-init", A, 'init is "scaled" or "normc"', craft(edit(h, arch=dict(arch, init="xavier")), body)),
        # --- body: sizes, padding, floats ---
        ("body-short", B, "the body holds every declared array", craft(h, body[:-1])),
        ("bits-padding-set", B, "bits:K padding bits are 0", craft(h, body[:-1] + bytes([body[-1] | 0x80]))),
        ("float-nan", B, "floats are finite",
         craft(oh, ob[:6] + np.r_[np.zeros(7), np.nan].tobytes() + ob[70:])),
        ("seeds-missing", B, "a genome declares seeds",
         craft(edit(h, arrays=[{"name": "x", "dtype": "<u1", "shape": [1]}], sigmas=[]), b"\0")),
        ("seeds-u8", B, "seeds is bits:K or <u4", craft(edit(h, arrays=[dict(seeds, dtype="<u8")]), bytes(32))),
        ("seeds-2d", B, "seeds has shape [1 + M]", craft(edit(h, arrays=[dict(seeds, shape=[2, 2])]), body)),
        ("seeds-empty", B, "seeds holds at least the init offset",
         craft(edit(h, arrays=[dict(seeds, shape=[0])], sigmas=[]), b"")),
        ("genome-extra-array", B, "a genome declares no other arrays",
         craft(edit(h, arrays=[seeds, {"name": "x", "dtype": "<u1", "shape": [1]}]), body + b"\0")),
        ("genome-obs-arrays-without-obs-norm", B, "obs arrays only with obs_norm", craft(without(oh, "obs_norm"), ob)),
        ("obs-norm-names-missing-array", B, "obs_norm names declared arrays",
         craft(edit(oh, obs_norm={"mean": "obs_mean", "std": "sd"}), ob)),
        ("obs-std-wrong-length", B, "obs arrays have shape [D]",
         craft(edit(oh, arrays=[o_seeds, o_mean, dict(o_std, shape=[7])]), ob[:-8])),
        ("obs-std-zero", B, "every obs std is > 0", craft(oh, ob[:-8] + np.zeros(1).tobytes())),
        ("obs-f4", B, "obs arrays are <f8",
         craft(edit(oh, arrays=[o_seeds, o_mean, dict(o_std, dtype="<f4")]), ob[:-32])),
        ("obs-norm-image-input", B, "obs_norm is for vector inputs",
         craft(edit(oh, arch=dict(oh["arch"], input=[2, 2, 2])), ob)),
        # --- body: derived genomes ---
        ("derived-seeds-shape-2", B, "a derived genome's seeds has shape [1]",
         craft(edit(dh, arrays=[dict(d_seeds, shape=[2]), d_kids]), db[:3] + bytes(3) + db[3:])),
        ("derived-children-missing", B, "a derived genome declares children", craft(edit(dh, arrays=[d_seeds]), db[:3])),
        ("derived-children-u4", B, "children is <u1",
         craft(edit(dh, arrays=[d_seeds, dict(d_kids, dtype="<u4")]), db + bytes(6))),
        ("derived-rice-ends-early", B, "the Rice stream holds every code",
         craft(edit(dh, derived=dict(dh["derived"], code="rice:0")), db[:3] + b"\xff\xff")),
        ("derived-rice-extra-byte", B, "the Rice stream has at most 7 padding bits",
         craft(edit(dh, derived=dict(dh["derived"], code="rice:0"), arrays=[d_seeds, dict(d_kids, shape=[3])]),
               db[:3] + rice0 + b"\0")),
        ("derived-rice-padding-set", B, "Rice padding bits are 0", craft(dh, db[:-1] + bytes([db[-1] | 0x80]))),
        ("derived-rice-index-2-32-minus-1", B, "every child index < 2^32 - 1",
         craft(edit(dh, derived=dict(dh["derived"], code="rice:31"), arrays=[d_seeds, dict(d_kids, shape=[len(too_big)])]),
               db[:3] + too_big)),
        # --- body: populations ---
        ("population-members-missing", B, "a population declares members",
         craft(edit(ph, arrays=ph["arrays"][:3]), pb[:-8], kind=2)),
        ("population-node-lengths-differ", B, "node arrays have one length",
         craft(edit(ph, arrays=[ph["arrays"][0], ph["arrays"][1], dict(ph["arrays"][2], shape=[1]), ph["arrays"][3]]),
               pb[:16] + pb[16:20] + pb[24:], kind=2)),
        ("population-node-sigma-f8", B, "node_sigma is <f4",
         craft(edit(ph, arrays=[ph["arrays"][0], ph["arrays"][1], dict(ph["arrays"][2], dtype="<f8"), ph["arrays"][3]]),
               pb[:16] + np.array([0.0, 0.1]).tobytes() + pb[24:], kind=2)),
        ("population-member-past-nodes", B, "a member is a node", craft(ph, nodes(members=(1, 7)), kind=2)),
        ("population-parent-later", B, "a node's parent has a smaller index", craft(ph, nodes(parent=(1, NO)), kind=2)),
        ("population-parent-self", B, "a node's parent has a smaller index", craft(ph, nodes(parent=(NO, 1)), kind=2)),
        ("population-root-sigma", B, "a root's node_sigma is 0", craft(ph, nodes(sigma=(0.5, 0.1)), kind=2)),
        ("population-node-child-root-5", B, "a root's node_child is 0 or 2^32 - 1", derived_nodes([5, 4])),
        ("population-node-child-parent-not-derived", B, "a node with a child index has a derived parent",
         derived_nodes([NO, 4])),
        ("population-node-child-wrong-offset", B, "a derived node's offset is the one its index derives",
         derived_nodes([0, 4], offset=7)),
        ("population-node-child-length", B, "node_child has one entry per node", derived_nodes([0, 4, 4])),
        # --- derived offsets need a table larger than the network ---
        ("derived-network-larger-than-table", "DgaSeedRangeError", "modulus = noise.length - N + 1 >= 1",
         craft(edit(dh, noise=dict(dh["noise"], length=100)), db)),
        ("population-derived-network-larger-than-table", "DgaSeedRangeError", "modulus >= 1 for derived nodes",
         derived_nodes([0, 4], header=edit(dph, noise=dict(dph["noise"], length=100)))),
        # --- trailing bytes ---
        ("trailing-bytes", "DgaTrailingBytesError", "no bytes after the declared arrays", craft(h, body + b"\0")),
        # --- decode time ---
        ("decode-offset-past-table", "DgaSeedRangeError", "every offset o has o <= len(T) - N",
         craft(h, encoding.pack_bits([100, 1, limit + 1, 3], 23))),
        ("decode-init-past-table", "DgaSeedRangeError", "every offset o has o <= len(T) - N",
         craft(edit(h, noise=dict(h["noise"])), encoding.pack_bits([limit + 1, 1, 2, 3], 23))),
        ("decode-table-sha256-differs", "NoiseTableMismatchError", "the table built from the identity has its sha256",
         craft(edit(h, noise=dict(h["noise"], sha256="0" * 64)), body)),
        ("decode-weights-not-finite", "NonFiniteWeightsError", "decoded weights are finite",
         craft(edit(h, sigmas=[[1, 3e38], [2, 0.01]]), body)),
        ("json-integer-4301-digits", H, "an integer has at most 4,300 digits",
         craft(text(h, '"sigmas":', '"meta":{"x":' + "9" * 4301 + '},"sigmas":'), body)),
        # --- error order: two defects, the first in order wins ---
        ("order-magic-before-version", "DgaBadMagicError", "magic before version",
         craft(h, body, magic=b"NOTADGA!", version=9)),
        ("order-version-before-flags", "DgaUnsupportedVersionError", "version before kind and flags",
         craft(h, body, version=9, kind=7, flags=0xFF)),
        ("order-kind-before-flags", "DgaUnknownKindError", "kind before flags", craft(h, body, kind=7, flags=0xFF)),
        ("order-header-too-large-before-truncated", "DgaHeaderTooLargeError", "header length cap before truncation",
         craft(h, body, hlen=1 << 30)),
        ("order-truncated-before-checksum", "DgaTruncatedError", "truncation before checksum",
         craft(h, body, hlen=5000, checksum=bytes(32))),
        ("order-checksum-before-header", "DgaChecksumError", "checksum before the header is parsed",
         craft(b"not json", body, checksum=bytes(32))),
        ("order-json-before-schema", H, "JSON rules before the schema (both header errors)",
         craft(text(edit(h, weights=1), '"format":"dga/1"', '"format":"dga/1","format":"x"'), body)),
        ("order-header-before-arch", H, "header schema before architecture",
         craft(edit(h, arch=dict(arch, init="xavier"), sigmas=[]), body)),
        ("order-arch-before-body", A, "architecture before body", craft(edit(h, arch=dict(arch, init="xavier")), body[:-1])),
        ("order-arch-before-seed-range", A, "architecture before the derived modulus",
         craft(edit(dh, noise=dict(dh["noise"], length=100), arch=dict(dh["arch"], init="xavier")), db)),
        ("order-body-before-seed-range", B, "body checks before the derived modulus",
         craft(edit(dh, noise=dict(dh["noise"], length=100)), db[:-1] + bytes([db[-1] | 0x80]))),
        ("order-node-child-rules-before-seed-range", B, "node_child structure before the derived modulus",
         derived_nodes([5, 4], header=edit(dph, noise=dict(dph["noise"], length=100)))),
        ("order-body-before-trailing", B, "body before trailing bytes",
         craft(h, body[:-1] + bytes([body[-1] | 0x80]) + b"\0")),
        ("order-seed-range-before-trailing", "DgaSeedRangeError", "derived modulus before trailing bytes",
         craft(edit(dh, noise=dict(dh["noise"], length=100)), db + b"\0")),
        ("order-read-before-decode", "DgaTrailingBytesError", "every read check before decoding",
         craft(h, encoding.pack_bits([100, 1, limit + 1, 3], 23) + b"\0")),
        ("order-header-before-node-rules", H, "header before body in a population",
         craft(edit(ph, format="dga/0"), nodes(parent=(1, NO)), kind=2)),
    ]
    assert len({c[0] for c in cases}) == len(cases)
    return [(f"{name}.dga", error, rule, data) for name, error, rule, data in cases]


def _conv(kernel: int, stride: int, padding: str) -> dict:
    return {"kind": "conv", "units": 2, "act": "relu", "kernel": kernel, "stride": stride, "padding": padding}
