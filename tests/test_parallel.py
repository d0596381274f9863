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
