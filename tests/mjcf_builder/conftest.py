import numpy as np
import pytest

from geometry import Design
from geometry.design import BOX_HIGH, BOX_LOW

NAMED = [Design.named(n) for n in ("d1n", "d2n", "d1star", "d2star")]


def random_designs(n: int, seed: int) -> list[Design]:
    rng = np.random.default_rng(seed)
    return [Design.from_box(rng.uniform(BOX_LOW, BOX_HIGH)) for _ in range(n)]


@pytest.fixture(scope="session")
def test_designs() -> list[Design]:
    return NAMED + random_designs(4, seed=7) + [Design(1.3, 1.3, 1.3, 50, 10), Design(0.7, 0.7, 0.7, 5, 0)]


@pytest.fixture(scope="session")
def mjx_designs() -> list[Design]:
    """One MJX batch: the named designs and 60 random ones (64 < 96, see FINDINGS' jaxlib trap)."""
    return NAMED + random_designs(60, seed=11)
