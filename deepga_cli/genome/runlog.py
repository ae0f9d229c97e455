"""A run folder's log.jsonl, read: the one reader of its generation records (resume, report, plot, runs).

`deepga train` appends one JSON object per generation, fsynced. A run killed
while writing leaves its last line cut short: that line is not a record and is
left out. Anything else that is not a record (a damaged or hand-edited line)
is a damaged log: `strict` readers (`deepga report`, `plot`) say so in one
line; tolerant ones read up to it (`deepga runs`, and `resume`, which rewrites
the log from its checkpoint). A record is an object with whole-number
``generation`` and ``frames``, so what a reader computes with them never meets
a string, a list or a bool.
"""

from __future__ import annotations

import json
from pathlib import Path

from deepga_cli.errors import RunFolderError


def parse(line: str) -> dict | None:
    """The generation record `line` holds, or None: not JSON, not an object, or without whole numbers
    ``generation`` and ``frames``."""
    try:
        rec = json.loads(line)
    except (ValueError, RecursionError):
        return None
    if not isinstance(rec, dict):
        return None
    if any(not isinstance(rec.get(k), int) or isinstance(rec.get(k), bool) for k in ("generation", "frames")):
        return None
    return rec


def read(path, strict: bool = True) -> list[tuple[str, dict]]:
    """The log's complete records in order, each with its line: ``[(line, record), ...]``; blank lines skipped.

    A last line that is not JSON (cut short by a kill, or being written) is left out. Any other line that is
    not a record: `strict`, a RunFolderError naming the file, the line and the fix; not `strict`, the records
    before it (what follows is not trusted). A missing file has no records.
    """
    path = Path(path)
    if not path.is_file():
        return []
    lines = path.read_text(errors="replace").splitlines()
    found = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        rec = parse(line)
        if rec is None:
            if not strict:
                break
            try:
                json.loads(line)
            except (ValueError, RecursionError):
                if not any(rest.strip() for rest in lines[i + 1:]):
                    break  # the line being written when the run stopped
                raise RunFolderError(f"{path} line {i + 1} is not JSON and complete records follow it; the log is"
                                     " damaged: `deepga resume` rewrites it from the checkpoint") from None
            raise RunFolderError(f"{path} line {i + 1} is not a generation record (an object with whole-number"
                                 " 'generation' and 'frames'); was this log written by deepga train?"
                                 " `deepga resume` rewrites it from the checkpoint")
        found.append((line, rec))
    return found
