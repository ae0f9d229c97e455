"""How a search explores the Hard Maze: the picture of paper SI Fig. "How different algorithms explore".

For one generation G of a run that recorded behaviours (``behaviors/``),
the figure shows the maze walls, the start and the goal with the radius that
counts as reaching it, and, in the paper's colours: blue crosses for the
final positions of that generation's offspring, red crosses for the selected
parents, orange dots joined by a thin line for the elites of generations
1..G, and black crosses for the novelty archive.  The maze file's y grows
downward, so the y-axis is inverted: start bottom left, goal top left, as in
the paper.
"""

from __future__ import annotations

import numpy as np

from deepga_cli.errors import ConfigError, RunFolderError
from deepga_cli.reporting.curves import require_matplotlib
from deepga_cli.reporting.runs import behavior_generations, load_behaviors, load_elites, load_run

def geometry():
    """The Hard Maze's walls, extent, start, goal and goal radius (`deepga_cli.envs.maze.MazeGeometry`, y downward)."""
    from deepga_cli.envs.maze import geometry as maze_geometry  # ~0.5 s of imports (gymnasium): only when drawing

    return maze_geometry()


def resolve_generation(folder, generation: int | None) -> tuple[int, list[int]]:
    """`generation` (default: the last) checked against the run's behaviors files; also returns them all."""
    have = behavior_generations(folder)
    if not have:
        raise RunFolderError(f"{folder} has no behaviors/gNNNNNN.npz files: only runs on an environment with a"
                             " behaviour characteristic (the Hard Maze) record final positions; plot-maze needs"
                             " such a run (e.g. `deepga train --algo ns` on the Hard Maze)")
    if generation is None:
        return have[-1], have
    if generation not in have:
        raise ConfigError(f"--generation {generation} has no behaviors file in {folder};"
                          f" it holds generations {have[0]} to {have[-1]} ({len(have)} files)")
    return generation, have


def maze_title(env_id: str) -> str:
    """'Hard Maze' or 'Image Hard Maze', from the run's env id."""
    return "Image Hard Maze" if "image" in env_id.lower() else "Hard Maze"


def maze_figure(folder, generation: int | None = None):
    """The exploration figure of run `folder` at `generation` (default: the last recorded).

    Args:
        folder: a run folder with ``behaviors/gNNNNNN.npz`` files.
        generation: the generation to show; the elites shown are those of
            every recorded generation up to it.
    Returns:
        (matplotlib Figure, the generation shown).

    Example:
        >>> fig, g = maze_figure("runs/maze-ns")
        >>> save_figure(fig, "maze.png")
    """
    require_matplotlib()
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    run = load_run(folder)
    g, have = resolve_generation(folder, generation)
    b = load_behaviors(folder, g)
    elites = load_elites(folder, [x for x in have if x <= g])
    maze = geometry()

    fig = Figure(figsize=(6.4, 6.4), layout="constrained")
    ax = fig.subplots()
    ax.add_collection(LineCollection(np.asarray(maze.walls, dtype=float), colors="black", linewidths=2))
    pop, archive = b["population"], b["archive"]
    parents = pop[b["parents"][b["parents"] >= 0]]
    ax.scatter(pop[:, 0], pop[:, 1], marker="x", s=14, lw=0.7, color="tab:blue", alpha=0.6,
               label=f"population ({len(pop)})", zorder=2)
    if len(archive):
        ax.scatter(archive[:, 0], archive[:, 1], marker="x", s=10, lw=0.6, color="black",
                   label=f"archive ({len(archive)})", zorder=3)
    ax.scatter(parents[:, 0], parents[:, 1], marker="x", s=40, lw=1.4, color="tab:red",
               label=f"selected parents ({len(parents)})", zorder=4)
    ax.plot(elites[:, 0], elites[:, 1], "-", color="tab:orange", lw=0.8, alpha=0.7, zorder=5)
    ax.scatter(elites[:, 0], elites[:, 1], s=16, color="tab:orange", label=f"elites, generations 1..{g}", zorder=5)
    ax.scatter([b["elite"][0]], [b["elite"][1]], s=60, color="tab:orange", edgecolors="black", zorder=6,
               label=f"elite of generation {g}")
    (sx, sy), (gx, gy), radius = maze.start, maze.goal, maze.goal_radius
    ax.add_patch(Circle((gx, gy), radius, facecolor="tab:green", alpha=0.2, edgecolor="tab:green", zorder=1))
    ax.plot([gx], [gy], "*", ms=14, color="tab:green", markeredgecolor="black", label="goal", zorder=7)
    ax.plot([sx], [sy], "s", ms=9, color="tab:purple", markeredgecolor="black", label="start", zorder=7)

    (x0, x1), (y0, y1) = maze.extent
    ax.set_xlim(x0, x1)
    ax.set_ylim(y1, y0)  # inverted: the maze's y grows downward
    ax.set_aspect("equal")
    ax.set_xlabel("x (maze units)")
    ax.set_ylabel("y (maze units, down)")
    ax.tick_params(labelsize="small")
    reached = int(np.sum(np.hypot(pop[:, 0] - gx, pop[:, 1] - gy) <= radius))
    ax.set_title(f"{maze_title(run.env_id)}, generation {g} of {have[-1]}: {run.label}, seed {run.seed}\n"
                 f"{reached} of {len(pop)} offspring end within {radius:g} of the goal", fontsize="medium")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", frameon=False)
    fig.set_size_inches(9.0, 6.4)
    return fig, g
