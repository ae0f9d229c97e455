"""Rendering a training run: a rich live display on a terminal, plain lines elsewhere."""

from __future__ import annotations

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


def record_line(r: dict, budget: int) -> str:
    """One generation as a plain line."""
    return (f"gen {r['generation']:>5}  frames {r['frames']:>13,}/{budget:,}  {r['fps']:>9,.0f} frames/s"
            f"  train best {r['train_best']:>9.1f}  median {r['train_median']:>9.1f}"
            f"  elite {r['elite_score']:>9.1f}  best elite {r['best_score']:>9.1f}")


def elite_basis(c) -> str:
    """What an elite's score is the mean of: its re-evaluation episodes, or (with none) its training episodes."""
    if c.elite_episodes:
        return "mean of its re-evaluation episodes"
    return "its training episode's score" if c.episodes == 1 else "mean of its training episodes"


class TrainDisplay:
    """Shows records as they come: a progress bar with ETA on a terminal, lines otherwise."""

    def __init__(self, console: Console, run, quiet: bool = False):
        self.console, self.run, self.quiet = console, run, quiet
        self.out = Console(file=console.file, highlight=False, soft_wrap=True)  # the summary prints even when quiet
        self.last = None
        self.live = console.is_terminal and not quiet
        self.progress = None

    def __enter__(self):
        c = self.run.config
        if not self.quiet:
            self.console.print(
                f"[bold]deepga train[/] {c.algo} on {self.run.env_spec.id}: {self.run.arch.name} "
                f"({self.run.arch.n_params:,} params), N={c.population} T={c.truncation} sigma={c.sigma:g}, "
                f"budget {c.frames:,} frames -> {self.run.folder}")
        if self.live:
            self.progress = Progress(
                TextColumn("gen {task.fields[gen]}"), BarColumn(), TextColumn("{task.completed:,.0f}/{task.total:,.0f} frames"),
                TimeElapsedColumn(), TimeRemainingColumn(), TextColumn("{task.fields[info]}"),
                console=self.console, transient=False)
            self.progress.start()
            self.task = self.progress.add_task("train", total=c.frames, completed=self.run.frames_total,
                                               gen=self.run.strategy.generation, info="")
        return self

    def update(self, r: dict) -> None:
        self.last = r
        if self.quiet:
            return
        if self.progress is not None:
            self.progress.update(self.task, completed=min(r["frames"], self.run.config.frames), gen=r["generation"],
                                 info=f"{r['fps']:,.0f} f/s  best {r['train_best']:.0f}  elite {r['elite_score']:.1f}")
        else:
            self.console.print(record_line(r, self.run.config.frames))

    def __exit__(self, *exc):
        if self.progress is not None:
            self.progress.stop()
        return False

    def summary(self) -> None:
        s = self.run.strategy
        folder = self.run.folder
        if s.best is None:
            self.out.print(f"nothing to do: the budget of {self.run.config.frames:,} frames is already spent")
            return
        self.out.print(
            f"done: {s.generation} generations, {self.run.frames_total:,} game frames, {self.run.wall_s:.0f} s; "
            f"best elite {s.best_score:.1f} (generation {s.best_generation}, {elite_basis(self.run.config)})")
        self.out.print(f"  {folder / 'best.dga'}  (current elite: {folder / 'elite.dga'}, log: {folder / 'log.jsonl'})")
