"""log.jsonl: one JSON object per step (t, contacts, rows, solver, iterations, residuals,
wall seconds), written as the run goes and flushed with every frame."""
from __future__ import annotations

import json
import os
from pathlib import Path


class StepLog:
    def __init__(self, path: Path, solver_name: str, keep_steps: int | None = None):
        """keep_steps: on resume, keep only the first that many lines (the checkpoint's)."""
        self.path = Path(path)
        self.solver_name = solver_name
        if keep_steps is None:
            self.file = open(self.path, "w")
        else:
            lines = self.path.read_text().splitlines(keepends=True)[:keep_steps] \
                if self.path.exists() else []
            tmp = self.path.with_name(self.path.name + ".tmp")   # a kill keeps the old log
            tmp.write_text("".join(lines))
            os.replace(tmp, self.path)
            self.file = open(self.path, "a")

    def add_step(self, stats) -> None:
        record = stats.as_dict()
        record["t"] = record.pop("time")
        record["solver"] = self.solver_name
        record["wall_seconds"] = (stats.seconds_neighbor + stats.seconds_assembly
                                  + stats.seconds_solve + stats.seconds_integrate)
        self.file.write(json.dumps(record) + "\n")

    def flush(self) -> None:
        self.file.flush()

    def close(self) -> None:
        if not self.file.closed:
            self.file.close()
