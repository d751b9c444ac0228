import pytest
import torch as th


@pytest.fixture(autouse=True)
def _one_thread():
    # Reproducible and fast on a small CPU machine
    th.set_num_threads(1)
