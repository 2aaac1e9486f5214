"""Monte Carlo chunks and row maps on a Dask LocalCluster give the local run's numbers, to
the last bit (two one-device workers against this one-device process: the same compiled
programs and the same merge order; propagate/executor.py). Skipped without the
``cluster`` extra."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # worker processes to start: in .ci/run's slow run

distributed = pytest.importorskip("distributed", reason="the 'cluster' extra (Dask "
                                  "distributed) is not installed")

from errorlab.errors import InputError  # noqa: E402
from errorlab.model.workflow import make_scenario  # noqa: E402
from errorlab.propagate.executor import DaskExecutor, connect, map_rows, using  # noqa: E402
from errorlab.propagate.montecarlo import perturbation_samples, run_montecarlo  # noqa: E402
from errorlab.propagate.problem import Problem, evaluate_rows_task  # noqa: E402
from errorlab.sources import REGISTRY  # noqa: E402


@pytest.fixture(scope="module")
def problem():
    sc = make_scenario([[170, 0], [170, 90]], [180, 0])
    return Problem(sc, {n: REGISTRY[n].default for n in ("trocar_roll_deg", "eye_radius_mm",
                                                          "instrument_offset_x_mm")})


@pytest.fixture(scope="module")
def client():
    import jax

    if len(jax.devices()) != 1:
        pytest.skip("the bit-for-bit comparison needs a one-device test process")
    c = connect(workers=2)
    yield c
    c.close()
    c.cluster.close()


def _same(a, b):
    for part in ("pooled", "per_target"):
        for k in ("mean", "sd", "min", "max", "quantiles", "p_within"):
            np.testing.assert_array_equal(getattr(a, part)[k], getattr(b, part)[k], err_msg=k)
    np.testing.assert_array_equal(a.pooled_counts, b.pooled_counts)
    np.testing.assert_array_equal(a.flag_fraction, b.flag_fraction)


@pytest.mark.parametrize("sampler", ["random", "sobol"])
def test_monte_carlo_on_a_cluster_equals_the_local_run(problem, client, sampler):
    # 7 chunks of 2048 (the last one partial) in 2 tasks of up to 4 chunks each
    kw = dict(sampler=sampler, chunk_size=2048, thresholds={"tip_error_mm": [0.3, 1.0]})
    local = run_montecarlo(problem, 13000, 5, **kw)
    with using(DaskExecutor(client)):
        remote = run_montecarlo(problem, 13000, 5, **kw)
    _same(local, remote)


def test_row_maps_on_a_cluster_equal_the_local_ones(problem, client):
    x = perturbation_samples(problem, 5000, 2)
    args = (problem.scenario, problem.nominal_trocar)
    local = map_rows(evaluate_rows_task, args, x, 1024)
    with using(DaskExecutor(client)):
        remote = map_rows(evaluate_rows_task, args, x, 1024)
    for a, b in zip(local, remote, strict=True):
        np.testing.assert_array_equal(a, b)
    # a simulated experiment's rows: each row's own target kept on the worker
    targets = np.arange(len(x)) % len(problem.scenario.targets_deg)
    local = problem.evaluate_own_targets(x, targets, 1024)
    with using(DaskExecutor(client)):
        remote = problem.evaluate_own_targets(x, targets, 1024)
    np.testing.assert_array_equal(local, remote)


def test_large_row_maps_send_no_large_graph(client):
    """A simulated experiment's 64 000 rows of 34 sources (17 MB) went to the cluster as
    one task, and distributed warned of a large graph on stderr; in tasks within
    ROW_TASK_BYTES the rows come back the same, with no warning."""
    import warnings

    rows = np.random.default_rng(3).normal(size=(64_000, 34))
    local = map_rows(np.negative, (), rows, 16_384)
    with warnings.catch_warnings(record=True) as caught, using(DaskExecutor(client)):
        warnings.simplefilter("always")
        remote = map_rows(np.negative, (), rows, 16_384)
    assert not [w for w in caught if "large graph" in str(w.message)]
    np.testing.assert_array_equal(remote, local)


def test_row_maps_of_the_same_arguments_one_after_another(client):
    """Each map scatters its arguments to the workers and lets them go when done. Under
    content-hashed keys the next map's scatter of the same arguments got the same key,
    which the scheduler then released: "lost dependencies", and the Sobol' and tolerance
    studies on --workers failed with a traceback or hung. Keys are now random."""
    rows = np.random.default_rng(4).normal(size=(4000, 34))
    args = (np.arange(34.0),)
    with using(DaskExecutor(client)):
        for _ in range(60):
            np.testing.assert_array_equal(map_rows(np.add, args, rows, 512), rows + args[0])


def test_a_local_cluster_warns_of_no_port_taken(client):
    """With port 8787 taken (here by the module's own cluster, or by anything else), a
    second LocalCluster starts without distributed's "Port 8787 is already in use"
    warning, and its scheduler serves HTTP on the loopback only."""
    import socket
    import warnings

    with socket.socket() as held, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            held.bind(("127.0.0.1", 8787))
        except OSError:  # taken already: the case under test all the same
            pass
        second = connect(workers=1)
        try:
            host = second.cluster.scheduler.http_server.address  # set by distributed
        finally:
            second.close()
            second.cluster.close()
    assert not [w for w in caught if "already in use" in str(w.message)]
    assert host == "127.0.0.1"


def test_a_port_that_speaks_no_dask_is_one_line():
    """A server that accepts the connection and never answers (a dashboard's port, any
    HTTP server) left the Client waiting forever; now one line after the timeout + 5 s."""
    import socket
    import threading

    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
        raised: list = []

        def attempt():
            try:
                connect(address, timeout="1s")
            except InputError as exc:
                raised.append(str(exc))

        thread = threading.Thread(target=attempt, daemon=True)  # so the code before fails
        thread.start()                                           # here rather than hang
        thread.join(30)
    assert raised and "no Dask scheduler answered" in raised[0] and "\n" not in raised[0]


def test_an_unreachable_scheduler_is_one_line():
    with pytest.raises(InputError, match="cannot reach the scheduler"):
        connect("tcp://127.0.0.1:9", timeout="1s")


@pytest.mark.parametrize("address", ["garbage", "tcp://", "http://x", ""])
def test_a_malformed_scheduler_address_is_one_line(address):
    # distributed raises ValueError for these, not OSError (a traceback before)
    with pytest.raises(InputError, match=r"--scheduler .*: not a scheduler address .*"
                                         r"allowed: an address such as tcp://HOST:8786"):
        connect(address, timeout="1s")


def test_workers_with_other_xla_emitters_are_refused(monkeypatch):
    """A worker whose XLA compiles with other emitters than this process would return
    other bits: connect() refuses it in one line, naming the flag to start it with."""
    from errorlab import devices
    from errorlab.propagate import executor

    mine = devices.emitter_flag_in_effect()
    if not mine:
        pytest.skip("this process runs XLA's default emitters (untested jaxlib)")
    monkeypatch.setattr(executor, "worker_env", lambda: dict(executor.WORKER_ENV))
    with pytest.raises(InputError, match=f"--workers 1: a Dask worker's XLA_FLAGS give no "
                       f"emitter flag, this process's {mine}"):
        connect(workers=1)
