"""`deepga import`: turn a genome the paper's authors published (a JSON seed list) into a `.dga`.

Such et al. 2018 released evolved genomes as ``[i0, [offset, power], ...]``
(``docs/published-genomes.md``). The file written records the
paper's noise table, the 4M-parameter "large" Atari net for the game's
minimal action set and the "paper-2018" preprocessing profile, so that
`deepga info`, `decode` and `eval` treat it like any genome deepga evolved.
"""

from __future__ import annotations

from pathlib import Path

import click

from deepga_cli import __version__
from deepga_cli.cli.common import build_progress, console, plural, print_json
from deepga_cli.envs import env_info, resolve_env
from deepga_cli.genome import dga, published
from deepga_cli.genome.genome import sigma_runs
from deepga_cli.genome.noise import GENERATOR, PAPER_LENGTH, PAPER_SEED, NoiseSpec, NoiseTable
from deepga_cli.policies.registry import atari_large


@click.command("import")
@click.argument("seeds", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--env", "env_name", required=True, help="The Atari game the genome plays (Frostbite, Skiing, ...).")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="Where to write the .dga genome.")
@click.option("--noise-length", type=click.IntRange(1, 2**32), default=PAPER_LENGTH, show_default=True,
              help="Noise table length; published genomes need the paper's 250M (shorter: a prefix, for tests).")
@click.option("--cache-dir", type=click.Path(file_okay=False, path_type=Path), envvar="DEEPGA_CACHE_DIR",
              default=None, show_envvar=True, help="Cache folder for noise tables [default: $XDG_CACHE_HOME/deepga].")
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary.")
def import_cmd(seeds, env_name, output, noise_length, cache_dir, as_json):
    """Convert SEEDS (the authors' JSON seed list, [init, [offset, power], ...]) into a .dga genome."""
    con = console(as_json)
    genome = published.load_seed_list(seeds)
    spec = resolve_env(env_name, profile=published.PROFILE)
    info = env_info(spec)
    arch = atari_large(input_shape=info.obs_shape, n_outputs=info.n_outputs)
    # Range errors need only the table's length: check before building a missing 1 GB table.
    published.check_range(genome, arch.n_params, noise_length, str(seeds))
    table = NoiseTable.open(NoiseSpec(GENERATOR, PAPER_SEED, noise_length), cache_dir, progress=build_progress(con))
    meta = {"deepga": __version__, "source": "published seed list", "imported_from": seeds.name}
    gf = published.import_genome(genome, arch, table.identity, spec.id, meta=meta, source=str(seeds))
    data = dga.write(output, gf)
    summary = {
        "output": str(output), "bytes": len(data), "env": gf.env, "arch": arch.name, "n_params": arch.n_params,
        "n_actions": info.n_outputs, "init_offset": genome.init, "n_mutations": len(genome),
        "sigmas": [[c, s] for c, s in sigma_runs(genome.sigmas)], "genome_sha256": genome.digest(),
        "noise": table.identity.to_json(),
    }
    if as_json:
        print_json(summary)
        return
    runs = ", ".join(f"{c} x {s:g}" for c, s in summary["sigmas"]) or "none"
    con.print(f"imported {seeds}: init {genome.init:,}, {plural(len(genome), 'mutation')} (sigma {runs})")
    con.print(f"  network {arch.name}, {arch.n_params:,} parameters for {info.n_outputs} actions of {spec.id}"
              f" (profile {published.PROFILE}); noise {table.identity.short()}")
    con.print(f"wrote {output} ({len(data):,} bytes); play it with `deepga eval {output}`")


COMMANDS = [import_cmd]
