"""The training display with a fake clock: progress per episode, ETA from the run's own rate, plain lines off a terminal."""

from __future__ import annotations

import io
from pathlib import Path
from types import SimpleNamespace

from rich.console import Console

from deepga_cli.cli.render import PLAIN_EVERY_S, Pace, TrainDisplay, clock_text
from deepga_cli.engine.config import TrainConfig
from deepga_cli.engine.generation import GenerationProgress


class FakeClock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


def fake_run(frames=10**6, generations=None, done_generations=0, frames_total=0):
    config = TrainConfig(env="HardMaze", arch="mlp-small", population=100, truncation=5, elite_candidates=1,
                         elite_episodes=0, frames=frames, generations=generations, noise_length=1 << 22)
    return SimpleNamespace(config=config, env_spec=SimpleNamespace(id="HardMaze-v0"),
                           arch=SimpleNamespace(name="mlp-small", n_params=1234), folder=Path("runs/x"),
                           frames_total=frames_total, partial=None, stopped=None,
                           strategy=SimpleNamespace(generation=done_generations, phase="population",
                                                    episodes_in_generation=lambda: 100))


def test_eta_comes_from_the_runs_average_rate_against_the_binding_limit():
    frames_bound = Pace(1_000_000, 100, 0, 0.0, now=0.0)
    # 100,000 frames and 0.5 generations in 100 s: the frame budget ends first (900 s left vs 19,900 s)
    assert frames_bound.eta(100_000, 0.5, now=100.0) == 900.0
    assert frames_bound.fraction(100_000, 0.5) == 0.1
    gens_bound = Pace(10**12, 10, 0, 0.0, now=0.0)  # a preset's placeholder budget: the generation limit binds
    assert gens_bound.eta(100_000, 0.5, now=100.0) == 1900.0
    assert gens_bound.fraction(100_000, 0.5) == 0.05
    assert Pace(10, None, 0, 0.0, now=0.0).eta(0, 0.0, now=5.0) is None  # nothing played yet: unknown
    assert clock_text(None) == "-:--:--" and clock_text(3725) == "1:02:05" and clock_text(90000) == "1d 1:00:00"


def progress(g, done, total=100, phase="population", frames_per=400, before=0):
    return GenerationProgress(g, phase, done, total, done * frames_per, before + done * frames_per)


def test_plain_lines_at_least_every_30_s_inside_a_long_generation():
    clock = FakeClock()
    buf = io.StringIO()
    run = fake_run(frames=10**12, generations=4)
    with TrainDisplay(Console(file=buf, force_terminal=False, width=200), run, clock=clock) as d:
        for done in range(1, 101):
            clock.t += 1.0  # an episode a second: a 100-second generation
            d.episode(progress(1, done))
    lines = [line for line in buf.getvalue().splitlines() if line.startswith("gen ")]
    assert len(lines) == 100 // int(PLAIN_EVERY_S)  # at 30, 60 and 90 s
    assert lines[0] == ("gen 1/4 population: 30/100 episodes, 12,000 frames; run 12,000 frames; ETA 0:06:10")  # 3.7 generations left at 0.01 a second


def test_terminal_bar_names_the_generation_being_played_and_its_phase():
    clock = FakeClock()
    buf = io.StringIO()
    run = fake_run(frames=1_000_000, done_generations=2, frames_total=80_000)
    with TrainDisplay(Console(file=buf, force_terminal=True, width=220), run, clock=clock) as d:
        clock.t += 10.0
        d.episode(progress(3, 40, before=80_000))
        clock.t += 10.0
        d.episode(progress(3, 100, phase="elite", before=80_000))
    text = buf.getvalue()
    assert "gen 3 population" in text and "gen 3 elite" in text
    assert "100/100 episodes, 40,000 frames; run 120,000/1,000,000 frames" in text
    assert "ETA 0:07:20" in text  # 40,000 frames in 20 s; 880,000 left


def test_after_the_last_generation_the_bar_says_done_not_a_generation_beyond():
    clock = FakeClock()
    buf = io.StringIO()
    run = fake_run(frames=10**12, generations=1)
    record = {"generation": 1, "frames": 40_000, "fps": 100.0, "train_best": 1.0, "elite_score": 1.0}
    with TrainDisplay(Console(file=buf, force_terminal=True, width=220), run, clock=clock) as d:
        clock.t += 5.0
        d.update(record)
    text = buf.getvalue()
    assert "gen 1/1 done" in text and "gen 2/1" not in text


def test_a_plain_line_comes_every_30_s_even_while_no_episode_ends():
    clock = FakeClock()
    buf = io.StringIO()
    with TrainDisplay(Console(file=buf, force_terminal=False, width=200), fake_run(frames=10**6), clock=clock) as d:
        clock.t += 29.0
        d.tick()  # what the display's thread does every second
        assert "episodes" not in buf.getvalue()
        clock.t += 1.0
        d.tick()
    lines = [line for line in buf.getvalue().splitlines() if line.startswith("gen ")]
    assert lines == ["gen 1 population: 0/100 episodes, 0 frames; run 0/1,000,000 frames; ETA -:--:--"]
