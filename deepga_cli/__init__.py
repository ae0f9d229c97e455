"""deepga: the Deep GA of Such et al. 2018 (arXiv:1712.06567) as a library and CLI."""

__version__ = "0.1.0"
