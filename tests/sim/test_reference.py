import pytest

from torchrl_vaenav.evaluation import fly_reference, success_rate


@pytest.mark.parametrize("layout", ["train", "rearranged"])
def test_reference_policy_bar(layout, tiny):
    """The full bar is 95% of 100 flights (recipes/fly_reference.py); here 20 flights, at least 19."""
    records = fly_reference(layout, range(20), progress=False, **tiny)
    assert success_rate(records) >= 0.95
    assert all(r.distance >= 36.0 for r in records if r.success)


def test_reference_policy_on_random_layouts(tiny):
    records = fly_reference("random", range(10), progress=False, **tiny)
    assert success_rate(records) >= 0.9
