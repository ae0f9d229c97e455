"""`deepga train` and `deepga resume`: run the GA, GA-NS or random search, show progress, print the elite."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from deepga_cli.cli.common import build_progress, console, max_table_gb, max_table_option, plural
from deepga_cli.cli.render import TrainDisplay
from deepga_cli.cli.run_setup import LOG_KINDS, config_from_file, show_dry_run
from deepga_cli.cli.stopping import StopOnSignal
from deepga_cli.engine.config import ALGORITHMS, SEED_MODES, RunOptions, TrainConfig
from deepga_cli.engine.presets import PRESETS, TEST_EPISODES
from deepga_cli.envs import FAMILIES
from deepga_cli.errors import CheckpointWriteError
from deepga_cli.genome import dga
from deepga_cli.genome.atomic import write_atomic
from deepga_cli.genome.arch import INIT_RULES
from deepga_cli.policies.registry import ARCHITECTURES


class Frames(click.ParamType):
    """A count of game frames, accepting 1e9 and 1_000_000 as well as 1000000."""

    name = "frames"

    def convert(self, value, param, ctx):
        if isinstance(value, int):
            return value
        text = str(value).replace("_", "").replace(",", "")
        try:
            f = float(text)
        except ValueError:
            self.fail(f"{value!r} is not a number of frames (examples: 1e9, 5000000)", param, ctx)
        if not f.is_integer() or f <= 0:
            self.fail(f"{value!r} must be a whole number of frames > 0", param, ctx)
        return int(f)


def _schedule(ctx, param, value):
    """Parse --sigma-schedule 'GEN:SIGMA,GEN:SIGMA'."""
    if not value:
        return ()
    out = []
    for part in value.split(","):
        try:
            g, s = part.split(":")
            out.append((int(g), float(s)))
        except ValueError:
            raise click.BadParameter(f"{part!r} is not GENERATION:SIGMA (example: 1000:0.001)") from None
    return tuple(out)


_PROFILES = sorted({p for family in FAMILIES.values() for p in family.profiles})


def _options(f):
    opts = [
        click.option("--preset", type=click.Choice(sorted(PRESETS)), default="atari", show_default=True,
                     help="Starting values for every option below (quickstart: a few minutes on a laptop)."),
        click.option("--env", default=None,
                     help="Environment: an Atari game (Frostbite, ...), HardMaze, any Gymnasium id (Humanoid,"
                          " CartPole-v1) or module:Id for your own (see `deepga envs`)."),
        click.option("--algo", type=click.Choice(ALGORITHMS), default=None,
                     help="ga: the simple GA; rs: random search; ns: the GA selecting by novelty (GA-NS)."),
        click.option("--arch", type=click.Choice(sorted(ARCHITECTURES)), default=None,
                     help="Network [default: the preset's if it fits the env's observations, else the MLP for"
                          " vectors, a conv net for images]."),
        click.option("--init", type=click.Choice(INIT_RULES), default=None, help="Weight initialisation rule."),
        click.option("--frames", type=Frames(), default=None, help="Budget in game frames (e.g. 1e9)."),
        click.option("--generations", type=click.IntRange(1), default=None, help="Stop after this many generations too."),
        click.option("--population", type=int, default=None, help="Offspring per generation, N (the elite is the +1)."),
        click.option("--truncation", type=int, default=None, help="Parents per generation, T."),
        click.option("--sigma", type=float, default=None, help="Mutation power."),
        click.option("--sigma-schedule", callback=_schedule, default=None,
                     help="Sigma from given generations on, e.g. 1000:0.001."),
        click.option("--episodes", type=int, default=None, help="Training episodes per individual."),
        click.option("--elite-candidates", type=int, default=None, help="Candidates re-evaluated for the elite."),
        click.option("--elite-episodes", type=int, default=None, help="Re-evaluation episodes per candidate (0: none)."),
        click.option("--max-episode-frames", type=Frames(), default=None, help="Cap of one episode in game frames."),
        click.option("--seed", type=click.IntRange(0, 2**63 - 1), default=None, help="Run seed."),
        click.option("--noise-length", type=click.IntRange(1, 2**32), default=None,
                     help="Noise table length (a prefix of the paper's table)."),
        click.option("--preprocessing", "profile", type=click.Choice(_PROFILES), default=None,
                     help="Observation pipeline: Atari deepga-v1 (fast C++ env) or paper-2018 (the authors' own);"
                          " Hard Maze final-distance or per-step reward."),
        click.option("--seed-mode", type=click.Choice(SEED_MODES), default=None,
                     help="derived: each mutation stored as a child index of a few bits (the SI's compact encoding)."),
        click.option("--novelty-k", type=int, default=None, help="GA-NS: nearest neighbours averaged for novelty."),
        click.option("--archive-p", type=float, default=None, help="GA-NS: archive insertion probability."),
        click.option("--obs-norm-policies", type=int, default=None,
                     help="Normalise inputs by statistics of this many random policies' episodes (0: off)."),
    ]
    for o in reversed(opts):
        f = o(f)
    for p in f.__click_params__:  # each config option's help ends with the paper's value and the presets changing it
        if p.name in TrainConfig.__dataclass_fields__ and p.name not in ("env", "profile"):
            p.help = f"{p.help} {paper_default(p.name)}"
    return f


def paper_default(field: str) -> str:
    """'[paper: 1,000; quickstart 24, hard-maze 100]': the field's value in the paper's Atari set-up (SI Table 2,
    preset atari) and in each preset that changes it; '[default: 0]' where no preset does."""
    def show(v):
        if v in (None, ()):
            return "none"
        if field == "sigma_schedule":
            return ",".join(f"{g}:{x:g}" for g, x in v)
        return f"{v:,}" if isinstance(v, int) and not isinstance(v, bool) else str(v)

    paper = getattr(TrainConfig(), field)
    others = [f"{name} {show(getattr(c, field))}" for name, c in sorted(PRESETS.items()) if getattr(c, field) != paper]
    if not others:
        return f"[default: {show(paper)}]"
    return f"[paper: {show(paper)}; {', '.join(others)}]"


def _speed_options(f):
    f = click.option("--workers", type=click.IntRange(0), default=0, show_default=True,
                     help="Evaluation processes (0: one per CPU; 1: in this process).")(f)
    f = click.option("--slots", type=click.IntRange(1, 1024), default=16, show_default=True,
                     help="Episodes each worker plays at once.")(f)
    f = click.option("--device", type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True,
                     help="Where the forward passes run; environments always run on the CPU.")(f)
    f = click.option("--ray", "ray_address", default=None, metavar="ADDRESS",
                     help="Evaluate on the Ray cluster at ADDRESS ('auto' or HOST:PORT; pip install 'deepga[ray]');"
                          " --workers then counts actors, 0 = one per cluster CPU.")(f)
    f = click.option("--quiet", is_flag=True, help="Print only the final summary.")(f)
    f = click.option("--cache-dir", type=click.Path(file_okay=False, path_type=Path), envvar="DEEPGA_CACHE_DIR",
                     default=None, show_envvar=True, help="Cache folder for noise tables.")(f)
    f = click.option("--checkpoint-every", type=click.FloatRange(min=0, min_open=True), default=60.0,
                     show_default=True, metavar="SECONDS",
                     help="Also checkpoint the episodes finished so far this often inside a generation.")(f)
    f = click.option("--recalibrate", is_flag=True,
                     help="Measure again how many individuals a CPU worker keeps in play on this machine"
                          " (calibration.json in the cache folder, beside noise/; speed only, never results).")(f)
    return f


def _log_option(f):
    return click.option("--log", "log_kinds", multiple=True, type=click.Choice(LOG_KINDS),
                        help="Also log each generation to log.csv, tensorboard/ or W&B (repeat to combine;"
                             " pip install 'deepga[tensorboard]' / 'deepga[wandb]'); step = game frames.")(f)


@click.command("train")
@_options
@_speed_options
@_log_option
@click.option("-o", "--output", "--out", "out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Run folder [default: runs/ENV-ALGO-seedSEED].")
@click.option("--config", "config_file", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="Start from this config: a run's config.json (or a JSON of config fields); options given override it.")
@click.option("--dry-run", is_flag=True, help="Print the resolved config and the budget's estimated time, then exit.")
@click.option("--force", is_flag=True, help="Overwrite an existing run in --out.")
@click.option("--test-episodes", type=click.IntRange(0), default=None,
              help="Test episodes to score best.dga with at the end [default: from the preset; quickstart 8].")
def train_cmd(preset, workers, slots, device, ray_address, quiet, cache_dir, checkpoint_every, recalibrate, log_kinds,
              out, config_file, dry_run, force, test_episodes, **values):
    """Train with the GA, GA-NS or random search until the frame or generation budget is spent.

    Writes a run folder: config.json, log.jsonl, elite.dga, best.dga and
    checkpoint.dga (every generation and every --checkpoint-every seconds,
    atomically). Ctrl-C or SIGTERM stops it cleanly (exit 130 / 143);
    `deepga resume` continues it from the episode where it stopped.
    """
    from deepga_cli.engine import run as run_mod  # here, not at the top: torch loads in seconds, --help in none

    base = PRESETS[preset] if config_file is None else config_from_file(config_file, PRESETS[preset])
    changes = {k: v for k, v in values.items() if v is not None and (k != "sigma_schedule" or v)}
    if "population" in changes and "elite_candidates" not in changes:  # the preset's C follows a smaller N
        changes["elite_candidates"] = min(base.elite_candidates, changes["population"])
    config = base.replace(**changes)
    con = console(quiet)
    if values["arch"] is None:  # the preset's network, unless it does not fit the env's observations
        from deepga_cli.engine.network_choice import choose_network

        choice = choose_network(config)
        config = choice.config
        if choice.reason and not quiet:
            con.print(choice.reason)
    out = out or Path("runs") / f"{config.env.replace('/', '_').replace(':', '_')}-{config.algo}-seed{config.seed}"
    options = RunOptions(workers=workers, slots=slots, device=device, ray=ray_address)
    if dry_run:
        return show_dry_run(config, options, out, cache_dir, con)
    n = TEST_EPISODES.get(preset, 0) if test_episodes is None else test_episodes
    with run_mod.undo_failed_start(out, force):  # nothing to resume before the first checkpoint: a retry needs no --force
        run = run_mod.start(out, config, options, force=force, cache_dir=cache_dir, progress=build_progress(con),
                            test_episodes=n)
        _drive(run, con, quiet, checkpoint_every, log_kinds, recalibrate)
    if n and run.strategy.best is not None:
        _test(run, n, console())


@click.command("resume")
@click.argument("run_folder", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--frames", type=Frames(), default=None, help="New budget in game frames.")
@click.option("--generations", type=click.IntRange(1), default=None, help="New generation limit.")
@_speed_options
@_log_option
@click.option("--test-episodes", type=click.IntRange(0), default=None,
              help="Test episodes to score best.dga with at the end [default: as the run was started].")
@max_table_option("the run folder")
def resume_cmd(run_folder, frames, generations, workers, slots, device, ray_address, quiet, cache_dir,
               checkpoint_every, recalibrate, log_kinds, test_episodes):
    """Continue RUN_FOLDER from its last checkpoint, episode by episode (optionally with a new budget)."""
    from deepga_cli.engine import run as run_mod

    con = console(quiet)
    options = RunOptions(workers=workers, slots=slots, device=device, ray=ray_address)
    run = run_mod.resume(run_folder, frames, generations, options, cache_dir=cache_dir, progress=build_progress(con),
                         max_table_gb=max_table_gb())
    n = run.test_episodes if test_episodes is None else test_episodes
    tested = (run.folder / "test.json").exists()
    if not run_mod.budget_left(run):
        if n and not tested and run.strategy.best is not None:
            _test(run, n, console())
            return
        console().print(f"nothing to do: {run.folder} finished after {run.strategy.generation:,} generations and"
                        f" {run.frames_total:,} game frames; raise its budget with --frames or --generations")
        return
    done = len(run.partial.results) if run.partial is not None else 0
    con.print(f"resuming generation {run.strategy.generation + 1:,}: {done:,} of"
              f" {run.strategy.episodes_in_generation():,} episodes done")
    _drive(run, con, quiet, checkpoint_every, log_kinds, recalibrate)
    if n and run.strategy.best is not None:
        _test(run, n, console())


def _test(run, episodes: int, con) -> None:
    """Score best.dga on fresh test episodes (the paper's protocol, fewer episodes)."""
    from deepga_cli.engine.evaluate import START_PROTOCOL, evaluate, test_max_frames

    best = dga.read_genome(run.folder / "best.dga")
    cap = test_max_frames(run.env_spec)
    con.print(f"testing best.dga on {plural(episodes, 'episode')} ({START_PROTOCOL[run.env_spec.family]}, cap {cap:,} frames) ...")
    s = evaluate(best, run.table, episodes, seed=0, max_frames=cap, workers=run.options.workers, slots=run.options.slots,
                 device=run.options.device).summary()
    s["genome"] = "best.dga"
    try:  # beside the run, for `deepga report`
        write_atomic(run.folder / "test.json", (json.dumps(s, indent=2, sort_keys=True) + "\n").encode())
    except OSError as e:
        raise CheckpointWriteError(f"cannot write {run.folder / 'test.json'}: {e.strerror or e};"
                                   " the run itself is complete; free space and rerun the test with deepga eval") from None
    con.print(f"[bold]best elite test score[/]: mean {s['mean']:.1f}, median {s['median']:.1f}, "
              f"min {s['min']:.0f}, max {s['max']:.0f} over {plural(s['episodes'], 'episode')}"
              f" (full protocol: deepga eval {run.folder / 'best.dga'} --episodes 200)")


def _drive(run, con, quiet: bool, checkpoint_every: float = 60.0, log_kinds=(), recalibrate: bool = False) -> None:
    """Train with progress until the budget is spent or a signal stops the run (then exit 130 / 143)."""
    from deepga_cli.engine import run as run_mod
    from deepga_cli.engine.loggers import for_run

    _calibrate(run, con, quiet, recalibrate)
    display = TrainDisplay(con, run, quiet)
    with StopOnSignal() as stop, for_run(log_kinds, run) as loggers, display:
        for record in run_mod.train(run, progress=display.episode, stop=stop.event, checkpoint_every=checkpoint_every):
            display.update(record)
            loggers.log(record)
    if run.stopped is not None:
        p = run.stopped
        click.echo(f"stopped in generation {p.generation:,} after {p.episodes_done:,} of {p.episodes_total:,} episodes;"
                   f" continue with: deepga resume {run.folder}", err=True)
        sys.exit(stop.exit_code)
    display.summary()


def _calibrate(run, con, quiet: bool, recalibrate: bool = False) -> None:
    """Measure how many individuals a CPU worker keeps in play before the progress starts, saying so: the first
    run of a big net on a machine (speed only; `--recalibrate` forgets this machine's measurements first). The
    file is the one the workers read: in the cache folder of the run's noise table."""
    from deepga_cli.engine import calibrate

    folder = calibrate.cache_dir_of(run.table.path)
    if recalibrate:
        calibrate.forget(folder)
    if run.options.device != "cpu" or run.options.ray:
        return
    if calibrate.needed(run.arch, run.env_spec, folder):
        if not quiet:
            con.print(f"measuring how many individuals a worker keeps in play on this machine ({run.arch.name} on"
                      f" {run.env_spec.name}; once per machine, net and env, ~15 s on 2 cores) ...")
        calibrate.entry(run.arch, run.env_spec, folder)


@click.command("envs")
@click.option("--all", "show_all", is_flag=True, help="List every Atari game ale-py ships, not only the paper's 13.")
def envs_cmd(show_all):
    """List the environments `deepga train --env` accepts."""
    from deepga_cli.envs import PAPER_ATARI_GAMES, env_aliases, env_names

    con = console()
    names = env_names("atari") if show_all else list(PAPER_ATARI_GAMES)
    con.print(("Atari games shipped with ale-py:" if show_all else "The paper's 13 Atari games (--all for every game):"))
    con.print("  " + ", ".join(names))
    con.print("Hard Maze (--algo ns or ga; deterministic, 400 steps):")
    con.print("  " + ", ".join(env_names("maze")))
    mujoco = env_names("mujoco") if show_all else env_aliases("mujoco")
    con.print("MuJoCo (Gymnasium ids; a bare name is the newest version" + ("):" if show_all else ", --all for every id):"))
    con.print("  " + (", ".join(mujoco) or "none: install them with `pip install mujoco 'gymnasium[mujoco]'`"))
    con.print("Any other registered Gymnasium id (CartPole-v1, Acrobot-v1, Pendulum-v1, ...): Discrete or 1-D Box actions,")
    con.print("  vector or uint8 image observations. Your own env: --env package.module:EnvId imports the module")
    con.print("  (which registers EnvId with gymnasium.register) and makes the id, as gymnasium.make does.")


COMMANDS = [train_cmd, resume_cmd, envs_cmd]
