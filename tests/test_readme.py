"""The README's Python example runs as printed (a newcomer copies it), silently (no solver
banner), and its shaken bed stays in its box with every step solved."""
import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def test_python_api_example_runs_as_printed(capfd):
    section = README.read_text().split("## Python API", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.DOTALL).group(1)
    namespace = {}
    exec(compile(code, "README.md (Python API)", "exec"), namespace)
    sim, state, radii = namespace["sim"], namespace["state"], namespace["radii"]
    assert len(sim.history) == 200 and all(s.solved for s in sim.history)
    floor = 0.0005 * np.sin(2 * np.pi * 20.0 * state.time)   # the box's floor at the end
    assert np.all(state.position[:, 2] - radii > floor - 1e-6)
    assert np.all((state.position[:, :2] > radii[:, None] - 1e-6)
                  & (state.position[:, :2] < 0.15 - radii[:, None] + 1e-6))
    out, err = capfd.readouterr()
    assert out == "" and err == ""
