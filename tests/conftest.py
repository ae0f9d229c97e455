"""Shared fixtures: a session noise cache holding small prefix tables (never the 1 GB one)."""

from __future__ import annotations

import pytest

from deepga_cli.genome.noise import NoiseSpec, NoiseTable


@pytest.fixture(scope="session")
def noise_cache(tmp_path_factory):
    """A cache folder with the 2^22- and 2^23-value prefixes of the paper's table built."""
    folder = tmp_path_factory.mktemp("deepga-cache")
    for length in (1 << 22, 1 << 23):
        NoiseTable.open(NoiseSpec(length=length), cache_dir=folder)
    return folder
