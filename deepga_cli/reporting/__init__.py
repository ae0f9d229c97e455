"""Reports from run folders: learning curves, the paper's tables, the Hard Maze exploration picture and counts.

A layer beside the engine (`cli -> reporting -> {genome, envs}`): it reads
what `deepga train` wrote and returns data or matplotlib figures; it never
trains and never prints.  matplotlib is imported only when a figure is built;
`maze_progress` imports the maze (and gymnasium), so it is not imported here
and the CLI's help stays fast.
"""

from deepga_cli.reporting.curves import build_lines, curves_figure, save_figure
from deepga_cli.reporting.maze_plot import maze_figure
from deepga_cli.reporting.runs import RunData, final_score, load_run, load_runs
from deepga_cli.reporting.tables import Report, build_report

__all__ = [
    "build_lines", "curves_figure", "save_figure", "maze_figure", "RunData", "final_score", "load_run", "load_runs",
    "Report", "build_report",
]
