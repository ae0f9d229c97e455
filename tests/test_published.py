"""Published genomes (docs/published-genomes.md): import, decode, network and the paper-2018 profile.

Every reference here is computed independently in the test from the stated
formulas (numpy loops, float64 where the formula is real-valued), never by
calling the code under test twice.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from deepga_cli.cli.main import cli
from deepga_cli.envs import env_info, make_slots, resolve_env
from deepga_cli.envs.atari.paper2018 import PaperSlots, frame, grey, new_ale, resize_align_corners
from deepga_cli.errors import DgaSeedRangeError, SeedListError, UnknownNameError
from deepga_cli.genome import dga, published
from deepga_cli.genome.arch import Architecture, Layer, same_pads
from deepga_cli.genome.decode import decode
from deepga_cli.genome.noise import NoiseSpec, NoiseTable, generate
from deepga_cli.policies.registry import atari_large, nature_dqn
from deepga_cli.policies.torch_net import BatchedPolicy, module_from_flat

SMALL, LARGE = 1 << 22, 1 << 23
SHIPPED = Path(__file__).parents[1] / "examples" / "published"  # the paper's Frostbite agent, with its licence

# --- the image pipeline -------------------------------------------------------------


def _resize_reference(img: np.ndarray, oh: int, ow: int) -> np.ndarray:
    """Align-corners bilinear by its definition, pixel by pixel in float64.

    Sample positions are ``i * float32((H-1)/(out-1))`` in float32, as TensorFlow's
    resize_bilinear computes them (exact float64 positions differ by up to ~1e-5
    on a noisy image: float32 rounding of positions near 159).
    """
    h, w = img.shape
    out = np.empty((oh, ow))
    sy, sx = np.float32((h - 1) / (oh - 1)), np.float32((w - 1) / (ow - 1))
    for i in range(oh):
        y = float(np.float32(i) * sy)
        y0 = min(int(math.floor(y)), h - 1)
        y1, fy = min(y0 + 1, h - 1), y - y0
        for j in range(ow):
            x = float(np.float32(j) * sx)
            x0 = min(int(math.floor(x)), w - 1)
            x1, fx = min(x0 + 1, w - 1), x - x0
            top = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
            bottom = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
            out[i, j] = top * (1 - fy) + bottom * fy
    return out


def test_resize_ramp_and_corners():
    h, w = 210, 160
    ramp = (np.arange(h)[:, None] * 0.5 + np.arange(w)[None, :] * 0.25).astype(np.float32)
    out = resize_align_corners(ramp)
    assert out.shape == (84, 84) and out.dtype == np.float32
    # a bilinear resize reproduces a linear ramp exactly (up to float32 rounding)
    want = np.arange(84)[:, None] * (h - 1) / 83 * 0.5 + np.arange(84)[None, :] * (w - 1) / 83 * 0.25
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-4)
    for (i, j), (y, x) in {(0, 0): (0, 0), (0, 83): (0, w - 1), (83, 0): (h - 1, 0), (83, 83): (h - 1, w - 1)}.items():
        assert out[i, j] == ramp[y, x]  # corners map to corners, exactly


def test_resize_equals_definition_on_random_input():
    img = np.random.default_rng(0).random((210, 160), dtype=np.float32)
    np.testing.assert_allclose(resize_align_corners(img), _resize_reference(img.astype(np.float64), 84, 84), atol=2e-6)
    tiny = np.array([[0.0, 1.0], [2.0, 3.0]], np.float32)
    np.testing.assert_array_equal(resize_align_corners(tiny, 3, 3), [[0, 0.5, 1], [1, 1.5, 2], [2, 2.5, 3]])


def test_grey_and_max():
    rgb = np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 255], [10, 20, 30]]], np.uint8)
    want = np.array([0.299, 0.587, 0.114, 1.0, (0.299 * 10 + 0.587 * 20 + 0.114 * 30) / 255])
    np.testing.assert_allclose(grey(rgb)[0], want, rtol=1e-6)
    a = np.zeros((210, 160, 3), np.uint8)
    b = np.zeros_like(a)
    a[:105], b[105:] = 255, 255  # each frame lit on one half: the max is lit everywhere
    np.testing.assert_allclose(frame(a, b), 1.0, rtol=1e-6)


# --- decoding -------------------------------------------------------------------------


def _decode_reference(seeds: list, arch: Architecture, spec: NoiseSpec) -> np.ndarray:
    """theta = table[i0:i0+N] * scale (std/sqrt(fan_in) per weight, 0 per bias), then += p * table[i:i+N]."""
    n = arch.n_params
    t = generate(spec, 0, spec.length)
    theta = np.zeros(n, np.float32)
    pos, n_layers = 0, len(arch.layers)
    fan_in = int(np.prod(arch.input_shape))
    h, w, c = arch.input_shape if len(arch.input_shape) == 3 else (None, None, fan_in)
    for k, layer in enumerate(arch.layers):
        if layer.kind == "conv":
            shape = (layer.kernel, layer.kernel, c, layer.units)
            h, w = -(-h // layer.stride), -(-w // layer.stride)  # the test archs are all SAME padded
        else:
            shape = ((h * w * c) if h is not None else c, layer.units)
            h = w = None
        c = layer.units
        size, std = int(np.prod(shape)), (0.1 if k == n_layers - 1 else 1.0)
        scale = np.float32(std / math.sqrt(int(np.prod(shape[:-1]))))
        theta[pos : pos + size] = t[seeds[0] + pos : seeds[0] + pos + size] * scale
        pos += size + layer.units  # the bias stays 0
    assert pos == n
    for offset, p in seeds[1:]:
        theta = theta + np.float32(p) * t[offset : offset + n]
    return theta


SMALL_ARCH = Architecture("small", (12, 12, 2), (
    Layer("conv", 4, "relu", kernel=4, stride=2, padding="same"),
    Layer("conv", 3, "relu", kernel=3, stride=1, padding="same"),
    Layer("dense", 8, "relu"), Layer("dense", 3, "linear"),
))


@pytest.mark.parametrize("arch, length", [(SMALL_ARCH, SMALL), (atari_large(n_outputs=18), LARGE)],
                         ids=["small-2^22", "atari-large-2^23"])
def test_decode_equals_formulas(noise_cache, arch, length):
    seeds = [12345, [4_000_000, 0.002], [17, 0.002], [250_001, 0.005], [0, 1.0]]
    genome = published.parse_seed_list(seeds)
    table = NoiseTable.open(NoiseSpec(length=length), noise_cache)
    got = decode(genome, arch, table)
    want = _decode_reference(seeds, arch, NoiseSpec(length=length))
    assert got.dtype == np.float32 and got.tobytes() == want.tobytes()


def test_table_check_values(noise_cache):
    t = NoiseTable.open(NoiseSpec(length=SMALL), noise_cache).data
    np.testing.assert_array_equal(t[:5], np.float32([-1.0856307, 0.99734545, 0.2829785, -1.5062947, -0.5786002]))


def test_atari_large_layout_and_same_padding():
    assert same_pads(84, 8, 4) == (2, 2)
    assert same_pads(21, 4, 2) == (1, 2)  # conv2: asymmetric, the extra pixel after
    assert same_pads(11, 3, 1) == (1, 1)
    for a in (4, 6, 18):
        assert atari_large(n_outputs=a).n_params == 4_043_424 + 513 * a
    assert nature_dqn(n_outputs=18).n_params == 1_693_362
    names = [t.name for t in atari_large().tensors()]
    assert names == ["conv1/w", "conv1/b", "conv2/w", "conv2/b", "conv3/w", "conv3/b", "fc/w", "fc/b", "out/w", "out/b"]
    arch = atari_large()
    assert (arch.init, arch.std_hidden, arch.std_out) == ("scaled", 1.0, 0.1)


def _forward_reference(theta: np.ndarray, arch: Architecture, x: np.ndarray) -> np.ndarray:
    """Explicit TF SAME padding, HWIO conv by loops, (H, W, C) flatten; float64."""
    pos = 0
    for k, layer in enumerate(arch.layers):
        if layer.kind == "conv":
            kk, s = layer.kernel, layer.stride
            h, w, c = x.shape
            oh, ow = -(-h // s), -(-w // s)
            ph, pw = max((oh - 1) * s + kk - h, 0), max((ow - 1) * s + kk - w, 0)
            xp = np.zeros((h + ph, w + pw, c))
            xp[ph // 2 : ph // 2 + h, pw // 2 : pw // 2 + w] = x
            wt = theta[pos : pos + kk * kk * c * layer.units].reshape(kk, kk, c, layer.units)
            pos += wt.size
            b = theta[pos : pos + layer.units]
            y = np.empty((oh, ow, layer.units))
            for i in range(oh):
                for j in range(ow):
                    y[i, j] = np.einsum("hwc,hwco->o", xp[i * s : i * s + kk, j * s : j * s + kk], wt) + b
        else:
            v = x.reshape(-1)  # (H, W, C) order
            wt = theta[pos : pos + v.size * layer.units].reshape(v.size, layer.units)
            pos += wt.size
            y = v @ wt + theta[pos : pos + layer.units]
        pos += layer.units
        x = np.maximum(y, 0) if layer.act == "relu" else y
    return x


def test_network_output_equals_reference(noise_cache):
    table = NoiseTable.open(NoiseSpec(length=SMALL), noise_cache)
    theta = decode(published.parse_seed_list([999, [5_000, 0.5]]), SMALL_ARCH, table)
    x = np.random.default_rng(1).random((12, 12, 2)).astype(np.float32)
    want = _forward_reference(theta.astype(np.float64), SMALL_ARCH, x.astype(np.float64))
    got = BatchedPolicy(SMALL_ARCH).forward(theta[None], x[None, None])[0, 0].numpy()
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5)
    import torch

    with torch.no_grad():
        np.testing.assert_allclose(module_from_flat(SMALL_ARCH, theta)(torch.from_numpy(x[None]))[0].numpy(), want,
                                   rtol=1e-4, atol=1e-5)


# --- parsing and the import command -------------------------------------------------------


def test_parse_and_round_trip():
    seeds = [157822315, [94987453, 0.002], [61990409, 0.002]]
    g = published.parse_seed_list(seeds)
    assert (g.init, g.offsets) == (157822315, (94987453, 61990409))
    assert published.to_seed_list(g) == [157822315, [94987453, float(np.float32(0.002))], [61990409, float(np.float32(0.002))]]
    with pytest.raises(DgaSeedRangeError, match="init offset 157,822,315 is out of range"):
        published.check_range(g, 4_052_658, LARGE)
    published.check_range(g, 4_052_658, 250_000_000)
    with pytest.raises(SeedListError, match="initialises with"):
        published.import_genome(g, atari_large(init="normc"), None, "ALE/Frostbite")


def test_the_shipped_frostbite_genome_is_the_authors_list():
    """examples/published/frostbite_2018.json: 266 seeds, every window inside the paper's table, the stated hash."""
    path = SHIPPED / "frostbite_2018.json"
    g = published.load_seed_list(path)
    assert (g.init, len(g)) == (157822315, 265)
    assert g.offsets[:2] == (94987453, 61990409) and g.offsets[-1] == 103521806
    assert {s for _, s in g.mutations} == {float(np.float32(0.002))}
    published.check_range(g, atari_large(n_outputs=18).n_params, 250_000_000)
    assert hashlib.sha256(path.read_bytes()).hexdigest() in (SHIPPED / "README.md").read_text()
    assert "Copyright (c) 2018 Uber Technologies, Inc." in (SHIPPED / "LICENSE").read_text()


@pytest.fixture
def invoke(noise_cache):
    runner = CliRunner()

    def run(*args):
        return runner.invoke(cli, [str(a) for a in args], env={"DEEPGA_CACHE_DIR": str(noise_cache)})

    return run


def test_import_cli_round_trip(invoke, tmp_path, noise_cache):
    seeds = [1000, [2000, 0.002], [3_000_000, 0.005]]
    src = tmp_path / "seeds.json"
    src.write_text(json.dumps(seeds))
    out = tmp_path / "elite.dga"
    r = invoke("import", src, "--env", "Frostbite", "-o", out, "--noise-length", LARGE)
    assert r.exit_code == 0, r.output
    gf = dga.read_genome(out)
    table = NoiseTable.open(NoiseSpec(length=LARGE), noise_cache)
    assert gf.genome == published.parse_seed_list(seeds)
    assert gf.noise == table.identity
    assert gf.arch == atari_large(n_outputs=18) and gf.arch.n_params == 4_052_658
    assert gf.env == {"id": "ALE/Frostbite", "profile": "paper-2018"}
    assert resolve_env(gf.env["id"], profile=gf.env["profile"]).profile == "paper-2018"
    info = invoke("info", out, "--json")
    assert json.loads(info.output)["env"]["profile"] == "paper-2018"


BAD = [
    ('{"init": 1}', "must be a JSON list"),
    ("[]", "is empty"),
    ('["1"]', "element 0 (the init offset) must be an integer"),
    ("[1.5]", "element 0 (the init offset) must be an integer"),
    ("[true]", "element 0 (the init offset) must be an integer"),
    ("[1, [2]]", "element 1 must be a pair"),
    ('[1, [2, "0.1"]]', "element 1 must be a pair"),
    ("[1, [2.0, 0.1]]", "element 1 must be a pair"),
    ("[1, [2, 0.1], 3]", "element 2 must be a pair"),
    ("[1, [2, -0.1]]", "mutation_power must be a finite number >= 0"),
    ("[1, [2, 1e300]]", "mutation_power must be a finite number >= 0"),
    ("[1, [2, NaN]]", "not a finite number"),
    ("[1, [2, 0.1]", "is not valid JSON"),
    ("[-1]", "must be >= 0"),
    ("[8388000, [1, 0.1]]", "init offset 8,388,000 is out of range"),
    ("[1, [4400000, 0.1]]", "mutation 1 offset 4,400,000 is out of range"),
    ("[" * 100_000 + "]" * 100_000, "nested too deeply"),  # was a RecursionError traceback
    ("[" + "9" * 5000 + "]", "is not a valid seed list"),  # Python's integer digit limit
]


@pytest.mark.parametrize("text, fragment", BAD, ids=[b[0][:40] for b in BAD])
def test_import_errors_are_one_line(invoke, tmp_path, text, fragment):
    src = tmp_path / "bad.json"
    src.write_text(text)
    r = invoke("import", src, "--env", "Frostbite", "-o", tmp_path / "x.dga", "--noise-length", LARGE)
    _one_error_line(r, fragment, "bad.json")
    assert not (tmp_path / "x.dga").exists()


def test_import_unknown_game(invoke, tmp_path):
    src = tmp_path / "s.json"
    src.write_text("[1]")
    r = invoke("import", src, "--env", "Frostbyte", "-o", tmp_path / "x.dga", "--noise-length", LARGE)
    _one_error_line(r, "did you mean 'Frostbite'")
    assert r.exit_code == UnknownNameError.exit_code


def _one_error_line(r, *fragments):
    assert r.exit_code != 0, r.output
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("deepga: error: "), r.stderr
    assert "Traceback" not in r.output and isinstance(r.exception, SystemExit)
    for f in fragments:
        assert f in lines[0], (f, lines[0])


# --- the paper-2018 slots --------------------------------------------------------------------

BREAKOUT = resolve_env("Breakout", profile="paper-2018")
SKIING = resolve_env("Skiing", profile="paper-2018")  # minimal set NOOP, RIGHT, LEFT: no FIRE reset


def _play(slots: PaperSlots, slot: int, seed: int, actions) -> tuple:
    obs = [slots.reset_slots(np.array([slot]), np.array([seed]))[0]]
    rewards, frames = [], []
    for a in actions:
        acts = np.zeros(slots.n_slots, np.int64)
        acts[slot] = a
        o, r, d, f = slots.step(acts)
        obs.append(o[slot].copy()), rewards.append(r[slot]), frames.append(f[slot])
        if d[slot]:
            break
    return np.stack(obs), np.array(rewards), np.array(frames)


def test_dispatch_and_info():
    assert isinstance(make_slots(BREAKOUT, 1, 100), PaperSlots)
    info = env_info(BREAKOUT)
    assert info.obs_shape == (84, 84, 4) and info.obs_dtype == "float32" and info.action_names[1] == "FIRE"
    assert env_info(resolve_env("Frostbite", profile="paper-2018")).n_outputs == 18
    with pytest.raises(UnknownNameError, match="paper-2018"):
        resolve_env("Breakout", profile="paper-2017")


def test_determinism_across_slots_and_history():
    actions = np.random.default_rng(3).integers(0, 4, 60)
    with PaperSlots(BREAKOUT, 2, max_frames=5000) as slots:
        a = _play(slots, 0, 42, actions)
        _play(slots, 1, 7, actions[::-1])  # other slot, other episode in between
        _play(slots, 0, 9, actions)
        b = _play(slots, 1, 42, actions)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_reset_noops_fire_frames_and_obs():
    with PaperSlots(BREAKOUT, 1, max_frames=40) as br, PaperSlots(SKIING, 1, max_frames=40) as sk:
        noops = set()
        for seed in range(40):
            o = br.reset_slots(np.array([0]), np.array([seed]))
            rec = br.reset_record(0)
            assert 1 <= rec.noops <= 30 and rec.noops == np.random.default_rng(seed).integers(1, 31)
            assert rec.fire_steps == 2 and rec.frames == rec.noops + 8
            noops.add(rec.noops)
            assert o.dtype == np.float32 and (o[0, ..., :3] == 0).all() and o[0, ..., 3].max() > 0
        assert len(noops) > 10
        sk.reset_slots(np.array([0]), np.array([5]))
        rec = sk.reset_record(0)
        assert rec.fire_steps == 0 and rec.frames == rec.noops
        obs, rewards, frames = _play(br, 0, 11, [0] * 20)
        assert frames[0] == br.reset_record(0).frames + 4 and frames.sum() == br.reset_record(0).frames + 40
        assert len(frames) == 10  # the cap, 40 frames after the reset, ends it
        assert obs.min() >= 0 and obs.max() <= 1
        np.testing.assert_array_equal(obs[1][..., 2], obs[0][..., 3])  # the stack shifts, newest last


def test_first_frame_equals_independent_pipeline():
    seed = 5
    with PaperSlots(SKIING, 1, max_frames=100) as sk:
        got = sk.reset_slots(np.array([0]), np.array([seed]))[0, ..., 3]
    ale = new_ale("skiing")  # replay the reset by hand: reset_game, then k NOOP frames
    ale.reset_game()
    screens = [ale.getScreenRGB()]
    for _ in range(int(np.random.default_rng(seed).integers(1, 31))):
        ale.act(ale.getMinimalActionSet()[0])
        screens.append(ale.getScreenRGB())
    g = [(s.astype(np.float64) / 255) @ np.array([0.299, 0.587, 0.114]) for s in screens[-2:]]
    want = _resize_reference(np.maximum(*g), 84, 84)
    np.testing.assert_allclose(got, want, atol=1e-5)
