import pytest

from torchrl_vaenav.sim import CorridorSim

TINY = {"width": 32, "height": 16}


@pytest.fixture
def tiny():
    """Camera size of the unit tests."""
    return dict(TINY)


@pytest.fixture
def make_sim():
    sims = []

    def make(**kwargs):
        sim = CorridorSim(**{**TINY, **kwargs})
        sims.append(sim)
        return sim

    yield make
    for sim in sims:
        sim.close()


def pytest_collection_modifyitems(config, items):
    """The slow end-to-end checks first (in their collected order): spread over the test workers (scripts/test.sh
    runs pytest-xdist), they start at once instead of leaving one worker busy at the end."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
