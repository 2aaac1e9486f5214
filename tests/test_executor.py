"""How a row map is cut into cluster tasks (propagate/executor.py), without a cluster."""

from __future__ import annotations

import numpy as np

from errorlab.propagate.executor import ROW_CHUNKS_PER_TASK, ROW_TASK_BYTES, rows_per_task


def test_row_tasks_are_whole_chunks_within_the_byte_budget():
    rng = np.random.default_rng(5)
    for _ in range(500):
        chunk = int(rng.integers(1, 70_000))
        row_bytes = int(rng.integers(8, 4_000))
        rows = rows_per_task(chunk, row_bytes)
        k, rest = divmod(rows, chunk)
        assert rest == 0 and 1 <= k <= ROW_CHUNKS_PER_TASK
        # more than one chunk only where they fit the budget; one chunk always
        assert k == 1 or rows * row_bytes <= ROW_TASK_BYTES
        # as many as fit, up to the cap
        assert k == ROW_CHUNKS_PER_TASK or (k + 1) * chunk * row_bytes > ROW_TASK_BYTES


def test_a_simulated_experiment_s_rows_are_split():
    # 34 float64 perturbation columns: one 16 384-row chunk is 4.5 MB, so one chunk a
    # task (64 000 rows in four tasks, not one of 17 MB); small chunks are grouped by four
    assert rows_per_task(16_384, 34 * 8) == 16_384
    assert rows_per_task(1_024, 34 * 8) == 4 * 1_024
