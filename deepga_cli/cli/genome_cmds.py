"""Commands on genomes and noise tables: `decode`, `info`, `compress`, `noise build|info|verify`."""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

import click
from rich.markup import escape

from deepga_cli.cli.common import build_progress, console, noise_options, open_table, print_json
from deepga_cli.genome import compact, dga, export
from deepga_cli.genome.atomic import write_atomic
from deepga_cli.genome.decode import decode
from deepga_cli.genome.genome import sigma_runs
from deepga_cli.genome.noise import GENERATOR, PAPER_LENGTH, PAPER_SEED, NoiseSpec, NoiseTable, build, default_cache_dir

GENOME_FILE = click.Path(exists=True, dir_okay=False, path_type=Path)


@click.command("decode")
@click.argument("genome", type=GENOME_FILE)
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True, help="Where to write the weights.")
@click.option("--format", "fmt", type=click.Choice(export.FORMATS), default=None, help="Output format [default: from the suffix, else h5].")
@noise_options
@click.option("--quiet", is_flag=True, help="Print nothing but errors.")
def decode_cmd(genome, output, fmt, cache_dir, noise_file, quiet):
    """Decode GENOME (.dga) into its full network and export it (HDF5 or .npz)."""
    con = console(quiet)
    data = genome.read_bytes()
    gf = dga.expect_genome(dga.loads(data, str(genome)), str(genome))
    fmt = fmt or ("npz" if output.suffix == ".npz" else "h5")
    table = open_table(gf.noise, cache_dir, noise_file, con)
    t0 = time.perf_counter()
    theta = decode(gf.genome, gf.arch, table)
    seconds = time.perf_counter() - t0
    attrs = export.export(output, gf, theta, hashlib.sha256(data).hexdigest(), fmt)
    con.print(f"decoded {genome} ({len(gf.genome)} mutations, {theta.size:,} parameters) in {seconds:.2f} s")
    con.print(f"wrote {output} ({fmt}); params_sha256 {attrs['params_sha256']}")


def genome_summary(path: Path, data: bytes, obj) -> dict:
    """The facts `info` reports, as JSON-ready data."""
    arch = obj.arch
    weights_bytes = arch.n_params * 4
    out = {
        "file": str(path),
        "file_bytes": len(data),
        "file_sha256": hashlib.sha256(data).hexdigest(),
        "format_version": dga.VERSION,
        "kind": "genome" if isinstance(obj, dga.GenomeFile) else "population",
        "noise": obj.noise.to_json(),
        "arch": arch.to_json(),
        "arch_name": arch.name,
        "n_params": arch.n_params,
        "tensors": {t.name: list(t.shape) for t in arch.tensors()},
        "env": obj.env,
        "meta": obj.meta,
        "obs_norm": obj.obs_mean is not None,
    }
    if isinstance(obj, dga.GenomeFile):
        g = obj.genome
        out.update(
            genome_sha256=g.digest(),
            init_offset=g.init,
            n_mutations=len(g),
            derived=g.children is not None,
            child_index_max=max(g.children, default=None) if g.children is not None else None,
            sigmas=[[c, s] for c, s in sigma_runs(g.sigmas)],
            compression_ratio=weights_bytes / len(data),
        )
    else:
        out.update(
            n_members=len(obj.genomes),
            n_mutations_max=max(_lengths(obj.genomes), default=0),
            state_keys=sorted(obj.state),
            compression_ratio=weights_bytes * len(obj.genomes) / len(data),
        )
    return out


def _lengths(genomes) -> list[int]:
    """Each member's mutation count; a population read from a file knows them without building its genomes."""
    return genomes.lengths() if hasattr(genomes, "lengths") else [len(g) for g in genomes]


@click.command("info")
@click.argument("genome", type=GENOME_FILE)
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def info_cmd(genome, as_json):
    """Summarise a .dga file: header, mutations, size and compression ratio."""
    data = genome.read_bytes()
    s = genome_summary(genome, data, dga.loads(data, str(genome)))
    if as_json:
        print_json(s)
        return
    con = console()
    con.print(f"[bold]{_text(s['file'])}[/]  .dga v{s['format_version']} {s['kind']}, {s['file_bytes']:,} bytes")
    con.print(f"  network     {_text(s['arch_name'])}: {s['n_params']:,} parameters, input {tuple(s['arch']['input'])}, "
              f"{s['arch']['output']} output, init {s['arch']['init']}")
    con.print(f"  noise table randn(seed={s['noise']['seed']}, n={s['noise']['length']:,}) sha256:{s['noise']['sha256'][:16]}")
    con.print(f"  env         {_text(s['env']['id'])} (profile {_text(s['env']['profile'])})")
    if s["kind"] == "genome":
        runs = ", ".join(f"{c} x {v:g}" for c, v in s["sigmas"]) or "none"
        con.print(f"  genome      init {s['init_offset']:,}, {s['n_mutations']} mutations (sigma {runs})")
        con.print(f"  identity    {s['genome_sha256']}")
        if s["derived"]:
            top = "none" if s["child_index_max"] is None else f"0..{s['child_index_max']:,}"
            con.print(f"  derived     offsets derived from child indices {top} (paper SI, smaller seeds)")
    else:
        con.print(f"  population  {s['n_members']} members, up to {s['n_mutations_max']} mutations")
    if s["obs_norm"]:
        con.print("  obs norm    per-dimension mean and std stored")
    for k, v in sorted(s["meta"].items()):
        con.print(f"  {_text(k):<11} {_text(v)}")
    con.print(f"  compression {s['compression_ratio']:,.0f}x against float32 weights")


def _text(value) -> str:
    """A string from a file, safe to print: rich markup escaped, control characters shown as escapes."""
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(value))
    return escape(text)


@click.command("compress")
@click.argument("genome", type=GENOME_FILE)
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="Where to write the compressed genome (may be GENOME itself).")
@click.option("--strip-meta", is_flag=True, help="Drop the optional provenance (meta); decoding never needs it.")
@noise_options
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
@click.option("--quiet", is_flag=True, help="Print nothing but errors.")
def compress_cmd(genome, output, strip_meta, cache_dir, noise_file, as_json, quiet):
    """Rewrite GENOME (.dga) as the smallest file that decodes to the same weights.

    Seeds at their minimal bit width (28 for the paper's table), a derived
    genome's child indices Rice-coded, the header deflated with the format's
    preset dictionary. Both files are decoded on the noise table and must give
    the same weight checksum before anything is written.
    """
    con = console(quiet or as_json)
    data = genome.read_bytes()
    gf = dga.expect_genome(dga.loads(data, str(genome)), str(genome))
    table = open_table(gf.noise, cache_dir, noise_file, con)
    out = compact.compress(gf, strip_meta)
    sha = compact.check_lossless(gf, out, table)
    write_atomic(output, out)
    weights = 4 * gf.arch.n_params
    s = {"input": str(genome), "output": str(output), "input_bytes": len(data), "output_bytes": len(out),
         "n_params": gf.arch.n_params, "weights_bytes": weights, "input_ratio": weights / len(data),
         "ratio": weights / len(out), "n_mutations": len(gf.genome), "derived": gf.genome.children is not None,
         "meta_stripped": bool(strip_meta and gf.meta), "params_sha256": sha}
    if as_json:
        print_json(s)
        return
    how = "derived child indices" if s["derived"] else "bit-packed seeds"
    con.print(f"{genome}: {len(data):,} bytes ({s['input_ratio']:,.0f}x) -> {output}: {len(out):,} bytes"
              f" ({s['ratio']:,.0f}x against {weights:,} bytes of float32 weights, header included)")
    con.print(f"  {len(gf.genome)} mutations as {how}; same params_sha256 {sha}")


@click.group("noise")
def noise_group():
    """Build, describe and verify the shared noise table."""


def _spec_options(f):
    f = click.option("--length", type=click.IntRange(1, 2**32), default=PAPER_LENGTH, show_default=True,
                     help="Values in the table (a shorter table is a prefix of the paper's).")(f)
    f = click.option("--seed", type=click.IntRange(0, 2**32 - 1), default=PAPER_SEED, show_default=True)(f)
    f = click.option("--cache-dir", type=click.Path(file_okay=False, path_type=Path), envvar="DEEPGA_CACHE_DIR",
                     default=None, show_envvar=True, help="Cache folder [default: $XDG_CACHE_HOME/deepga].")(f)
    return f


def _path(spec, cache_dir) -> Path:
    return Path(cache_dir or default_cache_dir()) / "noise" / spec.filename


@noise_group.command("build")
@_spec_options
@click.option("--force", is_flag=True, help="Rebuild even if the table is cached.")
def noise_build(length, seed, cache_dir, force):
    """Build the noise table into the cache (the paper's: 250M floats, 1 GB, ~10-30 s)."""
    con = console()
    spec = NoiseSpec(GENERATOR, seed, length)
    path = _path(spec, cache_dir)
    if path.exists() and not force:
        table = NoiseTable.open_file(path)
        con.print(f"{path} is already built ({table.identity.short()}); --force rebuilds it")
        return
    t0 = time.perf_counter()
    identity = build(spec, path, build_progress(con))
    con.print(f"built {path} in {time.perf_counter() - t0:.1f} s; sha256 {identity.sha256}")


@noise_group.command("info")
@_spec_options
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def noise_info(length, seed, cache_dir, as_json):
    """Print a cached table's identity and SHA-256 (checks size and probes)."""
    spec = NoiseSpec(GENERATOR, seed, length)
    path = _path(spec, cache_dir)
    table = NoiseTable.open(spec, cache_dir, build_missing=False)
    out = dict(table.identity.to_json(), path=str(path), bytes=len(table) * 4)
    if as_json:
        print_json(out)
    else:
        con = console()
        con.print(f"{path}\n  generator {out['generator']}\n  seed      {out['seed']}\n  length    {out['length']:,}"
                  f" ({out['bytes']:,} bytes)\n  sha256    {out['sha256']}")


@noise_group.command("verify")
@_spec_options
def noise_verify(length, seed, cache_dir):
    """Re-hash a cached table fully and compare with its recorded SHA-256."""
    spec = NoiseSpec(GENERATOR, seed, length)
    table = NoiseTable.open(spec, cache_dir, build_missing=False)
    t0 = time.perf_counter()
    sha = table.verify()
    console().print(f"{table.path}: OK, sha256 {sha} ({time.perf_counter() - t0:.1f} s)")


COMMANDS = [decode_cmd, info_cmd, compress_cmd, noise_group]
