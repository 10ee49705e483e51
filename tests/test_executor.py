import importlib.util
import sys

import pytest

from howwhy.studies.run.driver import run_studies
from howwhy.studies.run.executor import LocalExecutor, make_executor
from howwhy.studies.run.folder import RunOptions
from howwhy.studies.run.registry import Study


def cube(x):
    return x**3


def test_local_pool_returns_every_result():
    executor = LocalExecutor(workers=2)
    try:
        results = dict(executor.run(cube, [(x,) for x in range(6)]))
    finally:
        executor.close()
    assert results == {x: x**3 for x in range(6)}


def test_unknown_executor_is_rejected():
    with pytest.raises(ValueError, match="unknown executor 'spark'"):
        make_executor("spark")


def cube_study(ctx):
    results = ctx.units(cube, {f"u{x}": (x,) for x in range(3)})
    return {"sum": sum(results.values())}


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed")
def test_tiny_study_through_local_ray(tmp_path):
    import ray

    # this test module is not importable by Ray's workers: ship its functions by value
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, _node_ip_address="127.0.0.1")
    try:
        options = RunOptions(scale="quick", seed=0, out=tmp_path, executor="ray")
        run_studies(options, [Study("cubes", "Cubes", "tests", cube_study)], quiet=True)
    finally:
        ray.shutdown()
    assert (tmp_path / "cubes" / "results.json").read_text().count('"sum": 9') == 1
