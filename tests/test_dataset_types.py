"""Both readers follow the Dataset protocol; the BOP targets file reads back what was written."""
import inspect
import json
from pathlib import Path

import pytest

from taskpose.dataset import AuthorsDataset, BopDataset, Dataset, Target, load_dataset
from taskpose.dataset.bop import read_targets, write_targets
from taskpose.errors import InputError

FIXTURES = Path(__file__).parent / "fixtures"


def _protocol_methods():
    return {name: member for name, member in vars(Dataset).items()
            if callable(member) and not name.startswith("_")}


@pytest.mark.parametrize("folder, cls", [("bop_tiny", BopDataset), ("authors_tiny", AuthorsDataset)])
def test_each_reader_follows_the_dataset_protocol(folder, cls):
    ds = load_dataset(FIXTURES / folder)
    assert type(ds) is cls and isinstance(ds, Dataset)
    methods = _protocol_methods()
    assert {"targets", "gt", "scene_cloud", "model_cloud", "model_info", "task_model"} <= set(methods)
    for name, proto in methods.items():
        have = inspect.signature(getattr(cls, name))
        want = inspect.signature(proto)
        # same parameters, in the same order, with the same defaults: a caller may use either reader
        assert [(p.name, p.default) for p in have.parameters.values()] == \
               [(p.name, p.default) for p in want.parameters.values()], (cls.__name__, name)
    for attr in ("root", "split", "obj_ids", "scene_ids"):
        assert hasattr(ds, attr), attr
    t = ds.targets()[0]
    assert t.obj_id in ds.obj_ids and t.im_id in ds.image_ids(t.scene_id)


def test_an_object_without_the_interface_is_not_a_dataset():
    class Half:
        root, split, obj_ids, scene_ids = Path("."), "test", [], []

        def targets(self):
            return []

    assert not isinstance(Half(), Dataset)


def test_readers_cache_per_instance_not_per_process():
    """Memoised methods keep their results on the object: a dropped dataset frees its models."""
    import gc
    import weakref

    ds = load_dataset(FIXTURES / "authors_tiny")
    oid = ds.obj_ids[0]
    assert ds.model_cloud(oid) is ds.model_cloud(oid)
    assert ds.camera(oid, ds.image_ids(oid)[0]) is ds.camera(oid, ds.image_ids(oid)[-1])
    other = load_dataset(FIXTURES / "authors_tiny")
    assert other.model_cloud(oid) is not ds.model_cloud(oid)
    ref = weakref.ref(ds)
    del ds
    gc.collect()
    assert ref() is None


def test_targets_round_trip(tmp_path):
    targets = [Target(1, 0, 4, 1, "task4", "single"), Target(2, 7, 1, 2, None, "occ"), Target(3, 5, 2)]
    path = tmp_path / "test_targets_bop19.json"
    write_targets(path, targets)
    assert read_targets(path) == targets
    rows = json.loads(path.read_text())
    assert list(rows[0]) == ["im_id", "inst_count", "obj_id", "scene_id", "setting", "task"]  # BOP's order first


def test_targets_are_checked_against_the_dataset(tmp_path):
    path = tmp_path / "t.json"
    write_targets(path, [Target(1, 0, 9)])
    with pytest.raises(InputError, match="unknown obj_id 9") as e:
        read_targets(path, obj_ids={1, 2})
    assert e.value.path == path and e.value.row == 0
    with pytest.raises(InputError, match="no image 0 in scene 1"):
        read_targets(path, images={(1, 1)})
    write_targets(path, [Target(1, 0, 1, 1, None, "crowded")])
    with pytest.raises(InputError, match="unknown setting") as e:
        read_targets(path)
    assert e.value.field == "setting"


def test_run_estimation_checks_a_targets_file_as_the_dataset_does(tmp_path):
    from taskpose.estimators.run import run_estimation

    ds = load_dataset(FIXTURES / "bop_tiny")
    path = tmp_path / "targets.json"
    write_targets(path, [Target(ds.scene_ids[0], 999, ds.obj_ids[0])])
    with pytest.raises(InputError, match="no image 999"):
        run_estimation(ds, "ransac", tmp_path / "r.csv", targets=path, workers=1)
