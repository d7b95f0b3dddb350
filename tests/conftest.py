import pytest


@pytest.fixture(scope="module")
def local_ray():
    """One real local Ray per test module (loopback, no dashboard), shut down after it."""
    import ray

    ray.init(
        address="local",
        include_dashboard=False,
        num_cpus=2,
        log_to_driver=False,
        _node_ip_address="127.0.0.1",
    )
    yield
    ray.shutdown()
