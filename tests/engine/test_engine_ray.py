"""The Ray executor on a local Ray instance: the same stages, the same results."""

from __future__ import annotations

import pytest

ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_ray_runs_the_stages_unchanged(tmp_path, toy_reproduce, outputs, local_ray):
    from pipeline.engine.executors import RayExecutor

    summary, plan, _ = toy_reproduce(tmp_path / "local")
    assert summary.ok

    made = []

    def factory():
        made.append(RayExecutor())  # joins the running instance, leaves it running
        return made[-1]

    summary, _, err = toy_reproduce(tmp_path / "ray", executor=factory)
    assert summary.ok, err
    assert len(summary.ran) == len(plan.runs) and made[0].jobs == 1
    assert outputs(tmp_path / "ray", plan) == outputs(tmp_path / "local", plan)
    assert ray.is_initialized()

    summary, _, _ = toy_reproduce(tmp_path / "ray", executor=factory)  # cached: Ray is not asked
    assert summary.ran == [] and len(made) == 1
