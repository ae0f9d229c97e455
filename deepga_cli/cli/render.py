"""Rendering a training run: a rich live display on a terminal, plain lines elsewhere.

Progress moves with every finished episode (`GenerationProgress`), not once
per generation: the label names the generation being played and its phase,
the bar shows how far the run is against whichever limit ends it first
(frames or generations), and the ETA divides what is left by the run's own
average rate since this command started (no sliding window, so an ETA
appears even when one generation takes hours). Off a terminal a plain
progress line is printed at least every `PLAIN_EVERY_S` seconds during a
generation, besides the line per generation. Every time comes from `clock`,
so tests render with a fake one.
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn

from deepga_cli.cli.common import plural

if TYPE_CHECKING:  # engine.generation loads torch; `deepga --help` must not (test_cli_genome)
    from deepga_cli.engine.generation import GenerationProgress

PLAIN_EVERY_S = 30.0  # off a terminal: a progress line at least this often during a long generation
REFRESH_S = 0.1  # on a terminal: redraw at most this often (episodes may end thousands of times a second)
NO_FRAME_LIMIT = 10**12  # presets that end on a generation limit carry this placeholder frame budget


def record_line(r: dict, budget: int) -> str:
    """One generation as a plain line."""
    return (f"gen {r['generation']:>5}  frames {r['frames']:>13,}/{budget:,}  {r['fps']:>9,.0f} frames/s"
            f"  train best {r['train_best']:>9.1f}  median {r['train_median']:>9.1f}"
            f"  elite {r['elite_score']:>9.1f}  best elite {r['best_score']:>9.1f}")


def clock_text(seconds: float | None) -> str:
    """H:MM:SS (days as 'Nd H:MM:SS'), or -:--:-- when unknown."""
    if seconds is None:
        return "-:--:--"
    s = int(round(seconds))
    d, s = divmod(s, 86400)
    h, s = divmod(s, 3600)
    m, s = divmod(s, 60)
    return (f"{d}d " if d else "") + f"{h}:{m:02d}:{s:02d}"


def elite_basis(c) -> str:
    """What an elite's score is the mean of: its re-evaluation episodes, or (with none) its training episodes."""
    if c.elite_episodes:
        return "mean of its re-evaluation episodes"
    return "its training episode's score" if c.episodes == 1 else "mean of its training episodes"


class Pace:
    """How far a run is and when it ends, from its own average rate since `start`.

    A run ends at the first limit it reaches: `frames` game frames, or
    `generations` (if set). Its position on each is frames played and
    generations done, the current one counted by its finished episodes.
    """

    def __init__(self, frames_budget: int, generations: int | None, frames: int, generation_pos: float, now: float):
        self.frames_budget, self.generations = frames_budget, generations
        self.start = (frames, generation_pos, now)

    def fraction(self, frames: int, generation_pos: float) -> float:
        f = frames / self.frames_budget
        if self.generations:
            f = max(f, generation_pos / self.generations)
        return min(1.0, f)

    def eta(self, frames: int, generation_pos: float, now: float) -> float | None:
        """Seconds left at the run's average rate so far; None until something was played."""
        f0, g0, t0 = self.start
        dt = now - t0
        if dt <= 0:
            return None
        etas = []
        if frames > f0:
            etas.append(max(0.0, self.frames_budget - frames) / ((frames - f0) / dt))
        if self.generations and generation_pos > g0:
            etas.append(max(0.0, self.generations - generation_pos) / ((generation_pos - g0) / dt))
        return min(etas) if etas else None


class TrainDisplay:
    """Shows episodes and records as they come: a progress bar with ETA on a terminal, lines otherwise."""

    def __init__(self, console: Console, run, quiet: bool = False, clock=time.monotonic):
        self.console, self.run, self.quiet, self.clock = console, run, quiet, clock
        self.out = Console(file=console.file, highlight=False, soft_wrap=True)  # the summary prints even when quiet
        self.last = None
        self.live = console.is_terminal and not quiet
        self.progress = None
        self.info = ""
        self.latest = None  # the last progress seen (off a terminal)
        self.lock = threading.Lock()
        self._ticking = None  # the thread calling `tick`, off a terminal

    def __enter__(self):
        c, run = self.run.config, self.run
        if not self.quiet:
            limit = f"budget {c.frames:,} frames" if c.frames < NO_FRAME_LIMIT else "no frame limit"
            if c.generations:
                limit += f", {c.generations:,} generations"
            self.console.print(
                f"[bold]deepga train[/] {c.algo} on {run.env_spec.id}: {run.arch.name} "
                f"({run.arch.n_params:,} params), N={c.population} T={c.truncation} sigma={c.sigma:g}, "
                f"{limit} -> {run.folder}")
        now = self.clock()
        self.pace = Pace(c.frames, c.generations, run.frames_total, float(run.strategy.generation), now)
        self.last_line = self.last_draw = now
        if self.live:
            self.progress = Progress(
                TextColumn("{task.fields[label]}"), BarColumn(), TextColumn("{task.fields[stats]}"),
                TextColumn("ETA {task.fields[eta]}"), TextColumn("{task.fields[info]}"),
                console=self.console, transient=False, auto_refresh=False, get_time=self.clock)
            self.progress.start()
            g = run.strategy.generation + 1
            self.task = self.progress.add_task("train", total=1000, label=f"gen {g}", stats="", eta=clock_text(None),
                                               info="", completed=1000 * self.pace.fraction(run.frames_total, g - 1))
            self.progress.refresh()
        elif not self.quiet:
            from deepga_cli.engine.generation import GenerationProgress

            partial = getattr(run, "partial", None)
            done = len(partial.results) if partial is not None else 0
            self.latest = GenerationProgress(run.strategy.generation + 1, run.strategy.phase, done,
                                             run.strategy.episodes_in_generation(), 0, run.frames_total)
        if not self.live and not self.quiet and self.clock is time.monotonic:
            self._ticking = threading.Event()
            threading.Thread(target=self._tick_loop, args=(self._ticking,), daemon=True, name="progress").start()
        return self

    def _tick_loop(self, done: threading.Event) -> None:
        while not done.wait(1.0):
            self.tick()

    def _texts(self, p) -> tuple[str, str, str, float]:
        """(label, stats, eta, fraction of the run) after progress `p`."""
        c = self.run.config
        pos = p.generation - 1 + p.episodes_done / max(1, p.episodes_total)
        now = self.clock()
        gens = f"/{c.generations:,}" if c.generations else ""
        label = f"gen {p.generation:,}{gens} {p.phase}"
        run_frames = f"{p.run_frames:,}/{c.frames:,}" if c.frames < NO_FRAME_LIMIT else f"{p.run_frames:,}"
        stats = (f"{p.episodes_done:,}/{p.episodes_total:,} episodes, {p.generation_frames:,} frames;"
                 f" run {run_frames} frames")
        return label, stats, clock_text(self.pace.eta(p.run_frames, pos, now)), self.pace.fraction(p.run_frames, pos)

    def episode(self, p) -> None:
        """One more finished episode (`generation.GenerationProgress`)."""
        if self.quiet:
            return
        now = self.clock()
        if self.progress is not None:
            if now - self.last_draw < REFRESH_S and p.episodes_done < p.episodes_total:
                return
            label, stats, eta, f = self._texts(p)
            self.progress.update(self.task, completed=1000 * f, label=label, stats=stats, eta=eta, info=self.info)
            self.progress.refresh()
            self.last_draw = now
        else:
            self.latest = p
            self.tick()

    def tick(self) -> None:
        """Off a terminal: the progress line, if none was printed for `PLAIN_EVERY_S` (a thread calls this each second,
        so a line comes even while no episode ends)."""
        with self.lock:
            p, now = self.latest, self.clock()
            if p is None or now - self.last_line < PLAIN_EVERY_S:
                return
            label, stats, eta, _ = self._texts(p)
            self.console.print(f"{label}: {stats}; ETA {eta}")
            self.last_line = now

    def update(self, r: dict) -> None:
        """A finished generation's record."""
        self.last = r
        if self.quiet:
            return
        with self.lock:
            self.last_line = self.clock()
            if self.latest is not None:  # the next generation starts from 0 episodes
                from deepga_cli.engine.generation import GenerationProgress

                self.latest = GenerationProgress(r["generation"] + 1, "population", 0,
                                                self.run.strategy.episodes_in_generation(), 0, r["frames"])
            if self.progress is None:
                self.console.print(record_line(r, self.run.config.frames))
        if self.progress is not None:
            self.info = f"{r['fps']:,.0f} f/s  best {r['train_best']:.0f}  elite {r['elite_score']:.1f}"
            c = self.run.config
            g = r["generation"]
            eta = self.pace.eta(r["frames"], float(g), self.clock())
            over = r["frames"] >= c.frames or (c.generations is not None and g >= c.generations)
            gens = f"/{c.generations:,}" if c.generations else ""
            label = f"gen {g:,}{gens} done" if over else f"gen {g + 1:,}{gens}"  # the generation played next
            self.progress.update(self.task, completed=1000 * self.pace.fraction(r["frames"], g), info=self.info,
                                 label=label, eta=clock_text(0.0 if over else eta))
            self.progress.refresh()

    def __exit__(self, *exc):
        if self._ticking is not None:
            self._ticking.set()
        if self.progress is not None:
            self.progress.stop()
        return False

    def summary(self) -> None:
        s = self.run.strategy
        folder = self.run.folder
        if self.run.stopped is not None:
            return
        if s.best is None:
            self.out.print(f"nothing to do: the budget of {self.run.config.frames:,} frames is already spent")
            return
        self.out.print(
            f"done: {plural(s.generation, 'generation')}, {self.run.frames_total:,} game frames, {self.run.wall_s:.0f} s; "
            f"best elite {s.best_score:.1f} (generation {s.best_generation}, {elite_basis(self.run.config)})")
        self.out.print(f"  {folder / 'best.dga'}  (current elite: {folder / 'elite.dga'}, log: {folder / 'log.jsonl'})")
