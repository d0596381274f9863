import numpy as np
import pytest

from taskpose.parallel import InProcessExecutor, ProcessExecutor, item_rng, item_seed, make_executor


def draw(index_and_seed):
    index, seed = index_and_seed
    return item_rng(seed, index).normal(size=3).tolist()


def test_item_seeds_are_stable_and_distinct():
    seeds = [item_seed(7, k) for k in range(1000)]
    assert len(set(seeds)) == 1000
    assert seeds == [item_seed(7, k) for k in range(1000)]
    assert item_seed(8, 0) != item_seed(7, 0)
    assert all(0 <= s < 2**63 for s in seeds)
    with pytest.raises(ValueError):
        item_seed(1, -1)


def test_same_results_in_process_and_in_processes():
    items = [(k, 42) for k in range(40)]
    with InProcessExecutor() as ex:
        a = dict(ex.map(draw, items, chunksize=3))
    with ProcessExecutor(2) as ex:
        b = dict(ex.map(draw, items, chunksize=7))
    assert sorted(a) == list(range(40))
    assert a == b


def test_make_executor():
    assert isinstance(make_executor(1), InProcessExecutor)
    ex = make_executor(2)
    assert isinstance(ex, ProcessExecutor) and ex.workers == 2
    ex.close()
    with pytest.raises(ValueError):
        ProcessExecutor(0)


def slow_draw(index_and_seed):
    import time

    time.sleep(0.05)
    return draw(index_and_seed)


@pytest.fixture(scope="module")
def dask_local():
    from taskpose.parallel import DaskExecutor

    ex = DaskExecutor("local:2")
    yield ex
    ex.close()


def test_dask_cluster_gives_the_same_results(dask_local):
    items = [(k, 42) for k in range(30)]
    with InProcessExecutor() as ex:
        expected = dict(ex.map(draw, items, chunksize=4))
    got = list(dask_local.map(draw, items, chunksize=4))
    assert sorted(i for i, _ in got) == list(range(30))  # each item once
    assert dict(got) == expected


def test_dask_survives_a_killed_worker(dask_local):
    import os
    import signal
    import threading

    items = [(k, 5) for k in range(80)]
    with InProcessExecutor() as ex:
        expected = dict(ex.map(draw, items, chunksize=2))
    pids = list(dask_local.client.run(os.getpid).values())
    killer = threading.Timer(0.4, lambda: os.kill(pids[0], signal.SIGKILL))
    killer.start()
    got = list(dask_local.map(slow_draw, items, chunksize=2))
    killer.join()
    assert pids[0] not in dask_local.client.run(os.getpid).values()  # the kill happened
    assert sorted(i for i, _ in got) == list(range(80))  # nothing lost, nothing twice
    assert dict(got) == expected


def test_unknown_scheduler():
    with pytest.raises(ValueError, match="scheduler"):
        make_executor(scheduler="http://nowhere")


def test_auto_chunksize():
    from taskpose.parallel import auto_chunksize

    assert auto_chunksize(10_000, 2, 0.1) == 50      # 5 s of work per chunk
    assert auto_chunksize(40, 2, 0.1) == 5           # at least 4 chunks per worker
    assert auto_chunksize(1, 8, 1.0) == 1


def test_chunks_keep_the_overhead_small():
    assert InProcessExecutor().chunksize_for(0.1) == 1
    ex = ProcessExecutor(2)
    assert ex.chunksize_for(0.1) == 1          # 1 ms per chunk is < 2 % of 0.1 s
    assert ex.chunksize_for(0.001) == 50
    ex.close()


def test_dask_chunks_hold_seconds_of_work(dask_local):
    assert dask_local.chunksize_for(0.1) == 10  # 20 ms per chunk, 2 % of 1 s
