"""Commands on genomes and noise tables: `decode`, `info`, `compress`, `noise build|info|verify`."""

from __future__ import annotations

import hashlib
import time
from contextlib import contextmanager
from pathlib import Path

import click
from rich.markup import escape

from deepga_cli.cli.common import build_progress, console, noise_options, open_table, plural, print_json
from deepga_cli.engine import weight_formats
from deepga_cli.genome import compact, dga, export
from deepga_cli.genome.atomic import write_atomic
from deepga_cli.genome.decode import decode
from deepga_cli.genome.summary import genome_summary
from deepga_cli.errors import NoiseTableError, NonFiniteWeightsError
from deepga_cli.genome.noise import (GENERATOR, PAPER_LENGTH, PAPER_SEED, NoiseSpec, NoiseTable, build, cache_path,
                                     verify_file)

GENOME_FILE = click.Path(exists=True, dir_okay=False, path_type=Path)


@click.command("decode")
@click.argument("genome", type=GENOME_FILE)
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="Where to write the weights; the suffix picks the format: .h5, .npz, .onnx or .pt.")
@click.option("--format", "fmt", type=click.Choice(weight_formats.FORMATS), default=None,
              help="Output format, whatever the suffix [default: from the suffix].")
@noise_options
@click.option("--quiet", is_flag=True, help="Print nothing but errors.")
def decode_cmd(genome, output, fmt, cache_dir, noise_file, quiet):
    """Decode GENOME (.dga) into its full network and export it.

    \b
    .h5 / .hdf5  HDF5, one float32 dataset per tensor, checksums as attributes
    .npz         the same tensors for numpy
    .onnx        ONNX (opset 17): raw observations in, outputs (and action) out
    .pt          a torch state_dict (tensors only) for deepga_cli.api.PolicyNet
    """
    fmt = weight_formats.format_for(output, fmt)  # before any decoding: a wrong name fails at once
    con = console(quiet)
    data = genome.read_bytes()
    gf = dga.expect_genome(dga.loads(data, str(genome)), str(genome))
    table = open_table(gf.noise, cache_dir, noise_file, con)
    t0 = time.perf_counter()
    with _naming(genome):
        theta = decode(gf.genome, gf.arch, table)
    seconds = time.perf_counter() - t0
    if fmt in ("onnx", "pt"):
        from deepga_cli.engine import netexport  # here, not at the top: torch loads in seconds

        attrs = netexport.write_weights(output, gf, theta, hashlib.sha256(data).hexdigest(), fmt)
    else:
        attrs = export.export(output, gf, theta, hashlib.sha256(data).hexdigest(), fmt)
    con.print(f"decoded {genome} ({plural(len(gf.genome), 'mutation')}, {theta.size:,} parameters) in {seconds:.2f} s")
    how = f" opset {weight_formats.ONNX_OPSET}" if fmt == "onnx" else ""
    con.print(f"wrote {output} ({fmt}{how}); params_sha256 {attrs['params_sha256']}")


@contextmanager
def _naming(path):
    """Put the genome file in front of a NonFiniteWeightsError (decoding knows no file names)."""
    try:
        yield
    except NonFiniteWeightsError as e:
        raise NonFiniteWeightsError(f"{path}: {e}") from None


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
        con.print(f"  genome      init {s['init_offset']:,}, {plural(s['n_mutations'], 'mutation')} (sigma {runs})")
        con.print(f"  identity    {s['genome_sha256']}")
        if s["derived"]:
            top = "none" if s["child_index_max"] is None else f"0..{s['child_index_max']:,}"
            con.print(f"  derived     offsets derived from child indices {top} (paper SI, smaller seeds)")
    else:
        con.print(f"  population  {plural(s['n_members'], 'member')}, up to {plural(s['n_mutations_max'], 'mutation')}")
    if s["obs_norm"]:
        con.print("  obs norm    per-dimension mean and std stored")
    for k, v in sorted(s["meta"].items()):
        con.print(f"  {_text(k):<11} {_text(v)}")
    if s["compression_ratio"]:  # an empty population has no weights to compare with
        ratio = s["compression_ratio"]  # below 10, two significant digits: a long genome of a small net is < 1x
        con.print(f"  compression {ratio:,.0f}x against float32 weights" if ratio >= 10 else
                  f"  compression {ratio:.2g}x against float32 weights")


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
    with _naming(genome):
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
    con.print(f"  {plural(len(gf.genome), 'mutation')} as {how}; same params_sha256 {sha}")


@click.group("noise")
def noise_group():
    """Build, describe and verify the shared noise table."""


def _spec_options(f):
    f = click.option("--length", type=click.IntRange(1, 2**32), default=PAPER_LENGTH, show_default=True,
                     help="Values in the table (a shorter table is a prefix of the paper's).")(f)
    f = click.option("--seed", type=click.IntRange(0, 2**32 - 1), default=PAPER_SEED, show_default=True,
                     help="Seed of the table's generator, RandomState(seed).randn (the paper's: 123).")(f)
    f = click.option("--cache-dir", type=click.Path(file_okay=False, path_type=Path), envvar="DEEPGA_CACHE_DIR",
                     default=None, show_envvar=True, help="Cache folder [default: $XDG_CACHE_HOME/deepga].")(f)
    return f


def _verified_line(table: NoiseTable, seconds: float) -> str:
    done, total = table.blocks_verified
    return (f"all {total:,} blocks of {table.block_bytes >> 20} MiB match their digests (checked now, {seconds:.2f} s)"
            if done == total else f"{done:,} of {total:,} blocks checked against their digests")


def _built_path(spec, cache_dir) -> Path:
    """Where the cache keeps `spec`'s table; NoiseTableError naming the exact `noise build` command when it is not built."""
    path = cache_path(spec, cache_dir)
    if not path.exists():
        opts = "".join(f" --{k} {v}" for k, v, d in (("length", spec.length, PAPER_LENGTH), ("seed", spec.seed, PAPER_SEED))
                       if v != d)
        opts += f" --cache-dir {cache_dir}" if cache_dir else ""
        raise NoiseTableError(f"noise table {path} is not built; build it with `deepga noise build{opts}`")
    return path


def _built(spec, cache_dir) -> NoiseTable:
    """The cached table of `spec`, opened (its blocks not yet checked); NoiseTableError when it is not built."""
    _built_path(spec, cache_dir)
    return NoiseTable.open(spec, cache_dir, build_missing=False)


@noise_group.command("build")
@_spec_options
@click.option("--force", is_flag=True, help="Rebuild even if the table is cached.")
def noise_build(length, seed, cache_dir, force):
    """Build the noise table into the cache (the paper's: 250M floats, 1 GB, ~10-30 s)."""
    con = console()
    spec = NoiseSpec(GENERATOR, seed, length)
    path = cache_path(spec, cache_dir)
    if path.exists() and not force:
        table = NoiseTable.open_file(path)
        t0 = time.perf_counter()
        table.verify_blocks()
        con.print(f"{path} is already built ({table.identity.short()}; {_verified_line(table, time.perf_counter() - t0)});"
                  " --force rebuilds it")
        return
    t0 = time.perf_counter()
    identity = build(spec, path, build_progress(con))
    con.print(f"built {path} in {time.perf_counter() - t0:.1f} s; sha256 {identity.sha256}")


@noise_group.command("info")
@_spec_options
@click.option("--no-verify", is_flag=True, help="Skip checking every block against its digest (then reported as unverified).")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def noise_info(length, seed, cache_dir, no_verify, as_json):
    """Print a cached table's identity and SHA-256, after checking every block against its digest."""
    spec = NoiseSpec(GENERATOR, seed, length)
    table = _built(spec, cache_dir)
    t0 = time.perf_counter()
    if not no_verify:
        table.verify_blocks()
    seconds = time.perf_counter() - t0
    done, total = table.blocks_verified
    out = dict(table.identity.to_json(), path=str(table.path), bytes=len(table) * 4, blocks=total,
               block_bytes=table.block_bytes, blocks_verified=done, fully_verified=done == total,
               verify_s=None if no_verify else round(seconds, 3))
    if as_json:
        print_json(out)
    else:
        con = console()
        con.print(f"{table.path}\n  generator {out['generator']}\n  seed      {out['seed']}\n  length    {out['length']:,}"
                  f" ({out['bytes']:,} bytes)\n  sha256    {out['sha256']}\n  verified  {_verified_line(table, seconds)}")


@noise_group.command("verify")
@_spec_options
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def noise_verify(length, seed, cache_dir, as_json):
    """Re-hash a cached table fully against its SHA-256 (and add block digests to a table an older deepga built)."""
    spec = NoiseSpec(GENERATOR, seed, length)
    path = _built_path(spec, cache_dir)
    t0 = time.perf_counter()
    identity, wrote = verify_file(path)
    seconds = time.perf_counter() - t0
    if as_json:
        print_json({"path": str(path), "ok": True, "sha256": identity.sha256, "length": identity.length,
                    "seconds": round(seconds, 3), "wrote_block_digests": wrote})
        return
    con = console()
    con.print(f"{path}: OK, sha256 {identity.sha256} ({seconds:.1f} s)")
    if wrote:
        con.print(f"  wrote its block digests to {path.with_suffix('.json')} (they were missing or stale)")


COMMANDS = [decode_cmd, info_cmd, compress_cmd, noise_group]
