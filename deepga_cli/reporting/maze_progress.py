"""How far a Hard Maze run got along the one way round: counts and distances from its ``behaviors/`` files.

A run's elite says little on the Image Hard Maze at a small scale: it sits in
Trap 2, 39 from the goal, for GA-NS and the GA alike. Where the offspring
ended does differ, and `exploration` sums that up over every generation of a
run, with the stretches of `deepga_cli.envs.maze.route.REGIONS`:

  - how many offspring ended in each stretch, over all generations;
  - the first generation an offspring ended in each stretch or beyond;
  - the last generation's offspring per stretch;
  - in the top corridor (the goal's room and the goal included, the last
    stretches before the goal): the westernmost end and the end closest to
    the goal, which is how near the search came along the way round.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deepga_cli.envs.maze import GOAL
from deepga_cli.envs.maze.route import REGIONS, region
from deepga_cli.errors import RunFolderError
from deepga_cli.reporting.runs import behavior_generations, load_behaviors

NORTH = REGIONS.index("north of it")  # round the bend past the middle corridor
TOP = REGIONS.index("top corridor")


@dataclass(frozen=True)
class Exploration:
    """Where a run's offspring ended, per stretch of the way round (indices into `REGIONS`)."""

    generations: int  # behaviors files read
    ends: tuple[int, ...]  # offspring end positions per stretch, all generations together
    first: tuple[int | None, ...]  # first generation with an offspring in that stretch or beyond (None: never)
    last: tuple[int, ...]  # the last generation's offspring per stretch
    top_west_x: float | None  # westernmost end in the top corridor or beyond (None: none got there)
    top_closest: float | None  # the distance to the goal of the closest such end
    top_closest_xy: tuple[float, float] | None  # and where it was

    @property
    def furthest(self) -> int:
        """The furthest stretch any offspring ended in."""
        return max(r for r, g in enumerate(self.first) if g is not None)

    @property
    def past_middle(self) -> int:
        """End positions north of the middle corridor or further along."""
        return sum(self.ends[NORTH:])


def exploration(folder) -> Exploration:
    """The `Exploration` of the run in `folder`, from all of its ``behaviors/gNNNNNN.npz`` files.

    Raises:
        RunFolderError: the folder has no behaviors files, or one is unreadable.

    Example:
        >>> e = exploration("runs/image-maze-small/ns-seed3")
        >>> e.first[TOP], round(e.top_west_x, 1), round(e.top_closest, 1)
        (130, 92.1, 61.4)
    """
    gens = behavior_generations(folder)
    if not gens:
        raise RunFolderError(f"{folder} has no behaviors/gNNNNNN.npz files: only GA-NS and GA runs on a Hard Maze"
                             " write them")
    ends = np.zeros(len(REGIONS), np.int64)
    first: list[int | None] = [None] * len(REGIONS)
    counts = np.zeros(len(REGIONS), np.int64)  # the latest generation's
    west = closest = closest_xy = None
    for g in gens:
        pop = load_behaviors(folder, g)["population"].astype(np.float64)
        r = region(pop[:, 0], pop[:, 1])
        counts = np.bincount(r, minlength=len(REGIONS))
        ends += counts
        for stretch in range(int(r.max(initial=-1)) + 1):  # reaching one stretch passes those before
            if first[stretch] is None:
                first[stretch] = g
        top = pop[r >= TOP]
        if len(top):
            x = float(top[:, 0].min())
            west = x if west is None else min(west, x)
            d = np.hypot(top[:, 0] - GOAL[0], top[:, 1] - GOAL[1])
            i = int(np.argmin(d))
            if closest is None or d[i] < closest:
                closest, closest_xy = float(d[i]), (float(top[i, 0]), float(top[i, 1]))
    return Exploration(len(gens), tuple(int(n) for n in ends), tuple(first), tuple(int(n) for n in counts),
                       west, closest, closest_xy)
