"""pytest fixtures for testing against the plant (registered as a pytest plugin on install).

    @pytest.mark.flex_plant(parameters={"time_mode": "fast"})
    def test_something(flex_plant):
        flex_plant.client.publish("insertion/position_cmd", Float64(data=0.01))
"""

from __future__ import annotations

import pytest


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "flex_plant(parameters=None, namespace='', in_process=True): how the flex_plant fixture starts the plant")


@pytest.fixture
def flex_plant(request: pytest.FixtureRequest):
    """A running plant and a client node in an isolated ROS domain (see flex_instrument_sim.testing)."""
    from .testing import plant_session

    marker = request.node.get_closest_marker("flex_plant")
    with plant_session(**(marker.kwargs if marker else {})) as session:
        yield session
