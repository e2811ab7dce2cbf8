"""Batch runs: a matrix file crosses scenarios x vehicles x seeds x modes x parameter sweeps.

    results = run_batch(Path("matrix.toml"), Path("out"), workers=2)

Every run gets an id (a hash of its resolved configuration and its matrix coordinates) and a
directory ``out/runs/<run_id>/`` (recording, summary.json, status.json). The runs execute in
long-lived worker processes (libsumo is one SUMO per process; a worker restarts SUMO for each
run instead of paying the import again). A run that raises, times out or kills its worker is
recorded as failed with its reason and the batch carries on. ``out/results.parquet`` and
``out/results.csv`` hold one row per run (per ego) with its matrix coordinates and metrics.

Writes are atomic: a run is written into ``runs/<run_id>.partial/``, its status.json goes in
last, then the directory is renamed to ``runs/<run_id>``; only a directory with a status.json
saying "ok" counts as complete (``resume=True`` skips exactly those).

The modules:

- ``matrix``: the matrix file (MatrixSpec), its runs (RunSpec, load_matrix), the scenario patch;
- ``runs``: one run (execute_run) and its directory (partial, finalize, complete);
- ``pools``: the executors behind one interface (Pool): ProcessPool, RayPool, SequentialPool;
- ``results``: the batch directory's layout and the results table's columns (build_table),
  shared with vdm_traffic.report;
- ``api``: run_batch, BatchResult, describe.

The matrix format, outputs and executors are described in docs/batch.md. Ray is imported only
when ``executor="ray"`` is used (optional extra ``vdm-traffic[cluster]``).
"""

from vdm_traffic.batch.api import BatchResult, RunRecord, describe, run_batch
from vdm_traffic.batch.matrix import MatrixSpec, RunSpec, apply_patch, load_matrix
from vdm_traffic.batch.pools import EXECUTORS, Pool, ProcessPool, RayPool, RayWorker, SequentialPool, make_pool
from vdm_traffic.batch.results import build_table
from vdm_traffic.batch.runs import execute_run

__all__ = ["EXECUTORS", "BatchResult", "MatrixSpec", "Pool", "ProcessPool", "RayPool", "RayWorker", "RunRecord",
           "RunSpec", "SequentialPool", "apply_patch", "build_table", "describe", "execute_run", "load_matrix",
           "make_pool", "run_batch"]
