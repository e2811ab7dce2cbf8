"""The examples of docs/api.md run as written, and the docs carry the trajectory schema as defined."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from cosim_helpers import ROOT
from vdm_traffic.schema import markdown_table

EXAMPLES = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "api.md").read_text(), re.S)


@pytest.mark.sumo
@pytest.mark.parametrize("index", range(len(EXAMPLES)))
def test_api_example_runs(tmp_path, index):
    (tmp_path / "sumo_scenarios").symlink_to(ROOT / "sumo_scenarios")  # the examples' relative paths
    proc = subprocess.run([sys.executable, "-c", EXAMPLES[index]], capture_output=True, text=True, cwd=tmp_path,
                          timeout=300, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout.strip()
    assert out, "an example prints what it shows"
    if "full brake" in out:
        assert float(out.split()[-2]) < -6.0
    if "runs/" in EXAMPLES[index]:
        assert list((tmp_path / "runs").glob("*/summary.json"))


def test_examples_found():
    assert len(EXAMPLES) >= 4


def test_docs_list_the_trajectory_columns_as_defined():
    assert markdown_table() in (ROOT / "docs" / "cosim.md").read_text()


def test_docs_list_the_driver_fields_with_their_defaults():
    from vdm_traffic.driver.driver import config_table
    assert config_table() in (ROOT / "docs" / "scenario-format.md").read_text()
