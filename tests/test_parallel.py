import os

import numpy as np
import pytest

from taskpose.parallel import InProcessExecutor, ProcessExecutor, item_rng, item_seed, make_executor

_CALLER_NUMBA = os.environ.get("NUMBA_NUM_THREADS")  # before any cluster starts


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
    # the restarted worker was set to one thread too (a worker plugin, not a one-off call)
    assert set(dask_local.client.run(lambda: os.environ.get("NUMBA_NUM_THREADS")).values()) == {"1"}


def test_unknown_scheduler():
    with pytest.raises(ValueError, match="scheduler"):
        make_executor(scheduler="http://nowhere")


def test_chunks_keep_the_overhead_small():
    assert InProcessExecutor().chunksize_for(0.1) == 1
    ex = ProcessExecutor(2)
    assert ex.chunksize_for(0.1) == 1          # 1 ms per chunk is 1 % of 0.1 s
    assert ex.chunksize_for(0.001) == 100      # 1 % of 0.1 s of work
    ex.close()


def test_dask_chunks_hold_seconds_of_work(dask_local):
    # the measured overhead (or the 10 ms prior) is 1 % of each chunk's work
    overhead = dask_local.measured_overhead_s()
    assert 0 < overhead < 0.5
    assert dask_local.chunksize_for(0.1) == max(1, int(np.ceil(overhead / 0.01 / 0.1)))


class _Fixed(InProcessExecutor):
    workers = 2
    task_overhead_s = 0.01


def test_auto_chunks_shrink_towards_the_end_but_keep_the_overhead_under_5_percent():
    ex = _Fixed()
    assert ex.chunksize_for(0.1) == 10                  # 1 s of work for 10 ms of overhead
    assert ex.chunksize_for(0.1, remaining=1000) == 10
    assert ex.chunksize_for(0.1, remaining=12) == 3     # remaining / (2 workers)
    assert ex.chunksize_for(0.1, remaining=4) == 2      # 10 ms is 5 % of 2 x 0.1 s
    assert ex.chunksize_for(0.1, remaining=0) == 1      # but no more than still wanted
    assert ex.chunksize_for(100.0) == 1
    assert ex.chunksize_for(1e-6) == 1_000_000          # 1 s of fast items
    ex.task_overhead_s = 1.0                            # a slow scheduler: 100 s would be 1 % ...
    assert ex.chunksize_for(1.0) == 10                  # ... but a chunk holds at most 10 s of work


def test_cutter_keeps_groups_apart_and_every_item_once():
    from taskpose.parallel import _Cutter

    items = [(k, obj) for k, obj in enumerate([1, 1, 1, 2, 2, 3, 3, 3, 3, 3, 1])]
    sizes = iter([2, 4, 1, 3, 3, 3, 3])
    chunks = list(_Cutter(items, lambda: next(sizes), group=lambda it: it[1]))
    assert [[i for i, _ in c] for c in chunks] == [[0, 1], [2], [3], [4], [5, 6, 7], [8, 9], [10]]
    for c in chunks:
        assert len({it[1] for _, it in c}) == 1


def add_shared(shared, item):
    return shared["offset"] + item


def test_auto_chunks_and_shared_give_the_same_results_everywhere(dask_local):
    items = list(range(57))
    expected = {k: 1000 + k for k in items}
    with InProcessExecutor() as ex:
        assert dict(ex.map(add_shared, items, chunksize="auto", shared={"offset": 1000})) == expected
        assert sum(s.n for s in ex.chunk_stats) == 57
    with ProcessExecutor(2) as ex:
        got = list(ex.map(add_shared, items, chunksize="auto", shared={"offset": 1000}, seconds_per_item=1e-4))
        assert sorted(i for i, _ in got) == items and dict(got) == expected
    got = list(dask_local.map(add_shared, items, chunksize="auto", shared={"offset": 1000},
                              group=lambda k: k // 10, seconds_per_item=1e-4))
    assert sorted(i for i, _ in got) == items and dict(got) == expected
    with pytest.raises(ValueError):
        list(InProcessExecutor().map(draw, items, chunksize=0))


def test_chunk_stats_measure_work_inside_the_worker(dask_local):
    from taskpose.parallel import overhead_summary

    n0 = len(getattr(dask_local, "chunk_stats", []))
    items = [(k, 1) for k in range(12)]
    list(dask_local.map(slow_draw, items, chunksize=3))
    stats = list(dask_local.chunk_stats)[n0:]
    assert [s.n for s in stats] == [3, 3, 3, 3]
    for s in stats:
        assert 0.15 <= s.work_s < 1.0          # 3 x 50 ms of sleep, timed in the worker
        assert s.wall_s >= s.work_s and s.overhead_s >= 0
    summary = overhead_summary(stats)
    assert summary["chunks"] == 4 and summary["items"] == 12
    assert summary["seconds_per_item"] == pytest.approx(sum(s.work_s for s in stats) / 12)
    assert 0 <= summary["median_share"] < 5     # sane even on a loaded machine
    assert overhead_summary([])["chunks"] == 0


def test_an_endless_map_cuts_no_more_than_the_caller_still_wants():
    import itertools

    ex = _Fixed()
    wanted = [25]
    got = []
    for index, value in ex.map(lambda k: k, itertools.count(), chunksize="auto", remaining=lambda: wanted[0]):
        got.append(value)
        wanted[0] -= 1
        if wanted[0] == 0:
            break
    assert got == list(range(25))
    assert sum(s.n for s in ex.chunk_stats) == 25  # nothing cut beyond the 25 wanted


def test_a_local_cluster_leaves_the_callers_thread_settings_alone(dask_local):
    # numba raises if NUMBA_NUM_THREADS changes once its threads are up: the nannies'
    # pre-spawn environment must not leak into this process
    assert os.environ.get("NUMBA_NUM_THREADS") == _CALLER_NUMBA
    assert set(dask_local.client.run(lambda: os.environ.get("NUMBA_NUM_THREADS")).values()) == {"1"}


def _tick_interval():
    import dask

    return dask.config.get("distributed.admin.tick.interval")


def test_a_local_cluster_keeps_its_dask_settings_to_itself(dask_local):
    import dask
    import distributed  # noqa: F401 - its defaults

    # the workers poll rarely (the setting reached them) ...
    assert set(dask_local.client.run(_tick_interval).values()) == {"1s"}
    # ... and this process's Dask configuration is Dask's own again
    assert dask.config.get("distributed.admin.tick.interval") == "20ms"
    assert dask.config.get("distributed.worker.profile.enabled") is True


def test_worker_state_lives_with_its_executor():
    from taskpose.parallel import WorkerState, worker_state

    with pytest.raises(RuntimeError, match="executor"):
        worker_state()
    ex = InProcessExecutor()
    assert dict(ex.map(_state_id, [0, 1])) == {0: id(ex.state), 1: id(ex.state)}
    assert isinstance(ex.state, WorkerState) and InProcessExecutor().state is not ex.state
    with pytest.raises(RuntimeError, match="executor"):
        worker_state()  # the executor's state was active only while its chunks ran


def _state_id(_):
    from taskpose.parallel import worker_state

    return id(worker_state())


def _count(_):
    from taskpose.parallel import worker_state

    box = worker_state().get("test-count", lambda: [0])
    box[0] += 1
    return os.getpid(), box[0]


def test_a_worker_process_keeps_its_state_between_chunks():
    with ProcessExecutor(1) as ex:
        got = [r for _, r in sorted(ex.map(_count, range(4), chunksize=1))]
    assert len({pid for pid, _ in got}) == 1 and sorted(n for _, n in got) == [1, 2, 3, 4]
