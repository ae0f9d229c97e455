"""A population's members read lazily from its forest of shared mutation nodes (formats/dga.md, kind 2).

A population file stores genomes that share ancestors once, as nodes with a
parent each; a member is the path from a root to its node. Expanding every
member when the file is read costs the sum of their lengths, which a file of
one long chain makes quadratic in its size (20,000 nodes, each a member: 200M
offsets). `Members` keeps the forest and builds a member's `Genome` when it
is asked for, so reading stays linear and a caller pays only for the members
it uses; each member's length is known without expanding it.
"""

from __future__ import annotations

from collections.abc import Sequence

from deepga_cli.genome.genome import Genome

NO_PARENT = 0xFFFFFFFF


class Members(Sequence):
    """The genomes of a population, in member order, built on demand from the node arrays.

    Args:
        parent, offset, sigma: per node (lists); parents come before their children.
        children: per node, the child index (only read where `derived` is true).
        derived: per node, whether the node and all its ancestors are derived.
        members: the node of each member.
    """

    def __init__(self, parent: list, offset: list, sigma: list, children: list, derived: list, members: list):
        self._parent, self._offset, self._sigma = parent, offset, sigma
        self._children, self._derived, self._members = children, derived, members
        depth = [0] * len(parent)  # parents come first, so one pass gives every node's depth
        for i, p in enumerate(parent):
            if p != NO_PARENT:
                depth[i] = depth[p] + 1
        self._depth = depth

    def __len__(self) -> int:
        return len(self._members)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return tuple(self._genome(self._members[j]) for j in range(*i.indices(len(self))))
        return self._genome(self._members[i])

    @property
    def n_nodes(self) -> int:
        """Nodes of the forest, used by a member or not."""
        return len(self._parent)

    def length(self, i: int) -> int:
        """Mutations of member `i`, without building it."""
        return self._depth[self._members[i]]

    def lengths(self) -> list[int]:
        return [self._depth[m] for m in self._members]

    def _genome(self, node: int) -> Genome:
        member, par, path = node, self._parent, []
        while par[node] != NO_PARENT:
            path.append(node)
            node = par[node]
        path.reverse()
        offsets = tuple(self._offset[i] for i in path)
        sigmas = tuple(self._sigma[i] for i in path)
        kids = tuple(self._children[i] for i in path) if self._derived[member] else None
        return Genome(self._offset[node], offsets, sigmas, kids)

    def __eq__(self, other):
        if not isinstance(other, Sequence) or isinstance(other, (str, bytes)):
            return NotImplemented
        return len(self) == len(other) and all(a == b for a, b in zip(self, other))

    __hash__ = None

    def __repr__(self) -> str:
        return f"Members({len(self)} genomes, {len(self._parent)} nodes)"
