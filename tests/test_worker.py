"""The evaluation worker: several episodes of one genome share a weight row and one forward, with unchanged outcomes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from deepga_cli.engine.evaluator import InlineEvaluator, ProcessEvaluator, WorkerSetup
from deepga_cli.engine.strategies import Task
from deepga_cli.engine.worker import Episode, EpisodeRunner, one_torch_thread
from deepga_cli.envs import env_info, resolve_env
from deepga_cli.genome.genome import Genome
from deepga_cli.genome.noise import NoiseSpec, NoiseTable
from deepga_cli.policies.registry import build_architecture, conv_tiny, mlp_small, nature_dqn
from deepga_cli.policies.sparse import BackgroundPolicy
from deepga_cli.policies.torch_net import BatchedPolicy


@pytest.fixture(scope="module")
def table(noise_cache):
    return NoiseTable.open(NoiseSpec(length=1 << 22), cache_dir=noise_cache)


def episodes(genomes_and_counts, seed0=100):
    """Episodes in task order, as the evaluators queue them: every genome's episodes one after another
    (a genome's only episode takes the matrix-vector kernel, several share rows: `Episode.several`)."""
    out = []
    for t, (genome, n) in enumerate(genomes_and_counts):
        out += [Episode((t, e), genome, seed0 + 10 * t + e, n > 1) for e in range(n)]
    return out


def play(spec, arch, table, eps, n_slots, group=8, parents=(), lanes=None):
    with one_torch_thread():
        runner = EpisodeRunner(spec, arch, table, n_slots, max_frames=600, group=group, lanes=lanes)
        runner.set_parents(list(parents))
        try:
            results = {key: rest for key, *rest in runner.run(eps)}
        finally:
            runner.close()
    return results, runner.counts


def test_grouped_atari_episodes_equal_one_at_a_time(table):
    """Elite re-evaluation's shape (a few genomes x many episodes) next to single episodes: same scores, frames."""
    spec = resolve_env("Frostbite")
    arch = nature_dqn(n_outputs=env_info(spec).n_outputs)
    parent = Genome(7, (11,), (0.05,))
    work = [(parent.child(1000 + i, 0.05), n) for i, n in enumerate((5, 1, 4, 1, 3))]
    eps = episodes(work)
    alone, alone_counts = play(spec, arch, table, eps, n_slots=1, parents=[parent])
    grouped, counts = play(spec, arch, table, eps, n_slots=8, group=4, parents=[parent])
    assert grouped == alone
    two_lanes, _ = play(spec, arch, table, eps, n_slots=8, group=4, parents=[parent], lanes=2)  # the GPU path's turns
    assert two_lanes == alone
    assert alone_counts["observations"] == alone_counts["rows"]  # one slot: no sharing
    with one_torch_thread():
        share = BatchedPolicy(arch).shared_rows(2) == 2  # not on MKL's AVX2 path (an AMD EPYC): rows 1-3 differ
    if share:  # the weights were read once for several episodes: fewer row reads than episode steps
        assert counts["observations"] > 1.5 * counts["rows"], counts
    else:
        assert counts["observations"] == counts["rows"], counts
    assert len({score for score, _, _ in alone.values()}) > 1 or len({f for _, f, _ in alone.values()}) > 1


def test_individuals_in_play_never_change_outcomes(table, monkeypatch, tmp_path):
    """However many individuals a CPU worker keeps in play (1, 2 or 8: what a machine's calibration may pick),
    every episode's score and frames are the same; a GPU fills every slot, a small net every slot."""
    from deepga_cli.engine import calibrate, worker

    spec = resolve_env("Frostbite")
    arch = nature_dqn(n_outputs=env_info(spec).n_outputs)
    assert worker.play_rows(arch, "cuda", 16, spec) == 16 and worker.play_rows(mlp_small(), "cpu", 16, spec) == 16
    monkeypatch.setenv("DEEPGA_CACHE_DIR", str(tmp_path))  # a machine never calibrated: measured (here, faked) once
    monkeypatch.setattr(calibrate, "_MEMO", {})
    monkeypatch.setattr(calibrate, "measure", lambda a, s: {"machine": calibrate.machine(), "rows": 2,
                                                            "seconds": {"1": 1.0, "2": 0.5, "4": 0.9}})
    assert worker.play_rows(arch, "cpu", 16, spec) == 2 and worker.play_rows(arch, "cpu", 1, spec) == 1
    assert (tmp_path / "calibration.json").exists()
    parent = Genome(7, (11,), (0.05,))
    work = [(parent.child(3000 + i, 0.05), n) for i, n in enumerate((1, 1, 1, 4, 1, 1))]
    eps = episodes(work)
    alone, _ = play(spec, arch, table, eps, n_slots=1, parents=[parent])
    for k in (1, 2, 8):
        monkeypatch.setattr(worker, "play_rows", lambda arch, device, n_slots, env_spec, cache_dir=None, k=k: min(k, n_slots))
        got, counts = play(spec, arch, table, eps, n_slots=8, group=4, parents=[parent])
        assert got == alone, k
        assert counts["rows"] <= k * counts["forwards"], (k, counts)  # never more individuals in one forward
        if k == 8:
            # several individuals did share forwards (a call is of one kernel: the genome of 4 episodes takes its own)
            assert counts["rows"] > 1.2 * counts["forwards"], counts


def test_grouped_maze_episodes_equal_one_at_a_time_with_behaviours(table):
    """Continuous actions and behaviours: the Hard Maze with the 2 x 32 MLP, fixed weights and genomes mixed."""
    spec = resolve_env("HardMaze")
    info = env_info(spec)
    arch = mlp_small(input_shape=info.obs_shape, n_outputs=info.n_outputs, output="continuous")
    weights = np.random.default_rng(0).normal(0, 0.5, arch.n_params).astype(np.float32)
    work = [(Genome(3 + i, (), ()), n) for i, n in enumerate((3, 2, 1))] + [(weights, 4)]
    eps = episodes(work)
    alone, _ = play(spec, arch, table, eps, n_slots=1)
    grouped, counts = play(spec, arch, table, eps, n_slots=8, group=4)
    assert grouped == alone
    assert play(spec, arch, table, eps, n_slots=5, group=2, lanes=2)[0] == alone
    assert counts["observations"] > counts["rows"]
    assert all(bc is not None and len(bc) == 2 for _, _, bc in grouped.values())



def test_image_maze_runner_recomputes_the_robots_windows_and_plays_the_dense_episodes(table):
    """The Image Hard Maze's runner takes the background forward; whole episodes (returns, frames, final positions)
    are those of the dense forward, genomes grouped or not."""
    spec = resolve_env("ImageHardMaze")
    arch = build_architecture("conv-tiny", env_info(spec).obs_shape, 2)
    work = [(Genome(7 + i, (11 * i + 1,), (0.05,)), n) for i, n in enumerate((2, 1, 1))]
    eps = episodes(work)
    with one_torch_thread():
        runner = EpisodeRunner(spec, arch, table, 3, max_frames=600, group=2)
        assert isinstance(runner.policy, BackgroundPolicy)
        fast = {key: rest for key, *rest in runner.run(eps)}
        assert runner.policy.counts["touched"] > 5 * runner.policy.counts["dense"]
        runner.policy = BatchedPolicy(arch)  # the dense forward on the same lanes
        for lane in runner.lanes:
            lane.base = None
        dense = {key: rest for key, *rest in runner.run(eps)}
        runner.close()
    assert fast == dense and all(frames == 400 for _, frames, _ in fast.values())
    assert len({bc for _, _, bc in fast.values()}) == 3  # three genomes, three different final positions

@pytest.mark.parametrize("name, shape, outputs", [("atari-large", (84, 84, 4), 18), ("conv-small", (84, 84, 4), 2),
                                                  ("mlp-small", (11,), 2), ("mlp", (348,), 17)])
def test_shared_rows_really_share_bits(name, shape, outputs):
    """Whatever M `shared_rows` allows gives each observation the bits it gets alone, on fresh data, 1 and 2 threads."""
    arch = build_architecture(name, shape, outputs, **({} if name == "atari-large" else {"output": "continuous"}))
    policy = BatchedPolicy(arch)
    gen = torch.Generator().manual_seed(5)
    w = torch.randn(3, arch.n_params, generator=gen) * 0.05
    x = torch.rand(3, 8, *shape, generator=gen)
    before = torch.get_num_threads()
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            m = policy.shared_rows(8)
            assert 1 <= m <= 8
            alone = torch.cat([policy.forward(w, x[:, i : i + 1]) for i in range(m)], 1)
            assert torch.equal(policy.forward(w, x[:, :m]), alone)
            assert policy.shared_rows(2) == min(m, 2)
    finally:
        torch.set_num_threads(before)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
def test_cuda_path_takes_the_cpu_actions(table):
    """The GPU path on the same inputs: outputs to float tolerance, and the same episodes as the CPU path
    wherever no output is within tolerance of a tie (GPU arithmetic differs from the CPU's in the last bits)."""
    spec = resolve_env("Frostbite")
    arch = nature_dqn(n_outputs=env_info(spec).n_outputs)
    gen = torch.Generator().manual_seed(3)
    w = torch.randn(6, arch.n_params, generator=gen) * 0.05
    x = torch.rand(6, 3, 84, 84, 4, generator=gen)
    cpu = BatchedPolicy(arch).forward(w, x)
    gpu = BatchedPolicy(arch, "cuda").forward(w.cuda(), x.cuda()).cpu()
    torch.testing.assert_close(gpu, cpu, rtol=1e-3, atol=1e-4)
    top2 = cpu.topk(2, dim=-1).values
    clear = (top2[..., 0] - top2[..., 1]) > 1e-3
    assert torch.equal(gpu.argmax(-1)[clear], cpu.argmax(-1)[clear])
    parent = Genome(7, (11,), (0.05,))
    eps = episodes([(parent.child(1000 + i, 0.05), n) for i, n in enumerate((3, 1, 2))])
    with one_torch_thread():
        runner = EpisodeRunner(spec, arch, table, 8, max_frames=600, device="cuda")
        runner.set_parents([parent])
        results = {key: rest for key, *rest in runner.run(eps)}
        runner.close()
    assert sorted(results) == sorted(e.key for e in eps)
    assert runner.counts["forwards"] > 0 and len(runner.lanes) == 2


def test_a_small_phase_is_spread_over_all_workers(table):
    """Elite re-evaluation's few episodes go to every worker, not to the first one to ask; outcomes unchanged."""
    spec = resolve_env("Frostbite")
    arch = nature_dqn(n_outputs=env_info(spec).n_outputs)
    setup = WorkerSetup(spec, arch, str(table.path), table.identity, 8, 300)
    parent = Genome(7, (11,), (0.05,))
    tasks = [Task(parent.child(2000 + i, 0.05), (50 + i, 60 + i, 70 + i)) for i in range(2)]
    inline = InlineEvaluator(setup, table)
    try:
        expected = inline.evaluate(tasks, [parent])
    finally:
        inline.close()
    procs = ProcessEvaluator(setup, 2)
    try:
        assert procs.evaluate(tasks, [parent]) == expected
        assert procs.played == [3, 3]
    finally:
        procs.close()


def test_several_episodes_take_the_vector_kernel_where_rows_cannot_share(table, monkeypatch):
    """Where two GEMM rows do not each get their bits alone (MKL's AVX2 path), several episodes of a genome
    take the vector kernel of a genome's only episode: the same outcomes as single episodes, bit for bit."""
    spec = resolve_env("HardMaze")  # a return sums continuous moves: it shows the kernels' last bits
    arch = mlp_small(env_info(spec).obs_shape, env_info(spec).n_outputs)
    genome = Genome(5, (700,), (0.05,))
    single = [Episode(("one", e), genome, 40 + e, False) for e in range(3)]
    several = [Episode(("one", e), genome, 40 + e, True) for e in range(3)]
    alone, _ = play(spec, arch, table, single, n_slots=4)
    together, counts = play(spec, arch, table, several, n_slots=4)
    assert counts["rows"] < counts["observations"]  # here rows share: the matrix kernel ...
    assert together != alone  # ... whose last bits differ from the vector kernel's
    monkeypatch.setattr(BatchedPolicy, "shared_rows", lambda self, limit: 1)
    unshared, counts = play(spec, arch, table, several, n_slots=4)
    assert unshared == alone and counts["rows"] == counts["observations"]


def test_a_forward_of_both_kernels_counts_two_calls(table):
    """`counts["forwards"]` counts policy calls: a lane whose rows mix a genome's only episode (the vector kernel)
    and several episodes of another (the matrix kernel, where rows may share) forwards them in two calls."""
    from collections import deque

    spec = resolve_env("Frostbite")
    arch = conv_tiny(n_outputs=env_info(spec).n_outputs, output="argmax")  # a small net: every slot in play
    parent = Genome(7, (11,), (0.05,))
    eps = episodes([(parent.child(1, 0.05), 2), (parent.child(2, 0.05), 1)])
    with one_torch_thread():
        runner = EpisodeRunner(spec, arch, table, 4, max_frames=600)
        try:
            lane = runner.lanes[0]
            lane.fill(deque(eps), runner.policy.shared_rows(2))
            lane.launch()
            # where GEMM rows cannot share, several episodes take the vector kernel, each its own row
            kernels, rows = (2, 2) if runner.matrix else (1, 3)
            assert runner.counts == {"forwards": kernels, "rows": rows, "observations": 3}
        finally:
            runner.close()
