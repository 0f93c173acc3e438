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
