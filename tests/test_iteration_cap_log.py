"""A step the solver leaves at its iteration cap says so in log.jsonl, for every registered
solver (issue 11: the accuracy study and users read the cap from the log)."""
import json
import warnings

import pytest

from granular import driver
from granular.qp import SOLVERS

from test_driver import small_config


@pytest.mark.parametrize("name", sorted(SOLVERS))
def test_a_capped_step_is_logged_as_max_iterations(tmp_path, name):
    config = small_config(duration=0.02)
    config["run"]["solver"] = {"name": name, "tolerance": 1e-12, "max_iterations": 1,
                               "fallback": "none"}
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        out = driver.run(config, tmp_path / "run", quiet=True)
    records = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    capped = [r for r in records if r["status"].startswith("max iterations")]
    assert capped, [r["status"] for r in records]
    assert all(not r["solved"] and r["solver"] == name for r in capped)
