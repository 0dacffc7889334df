"""Shared fixtures: one torch thread, tiny training datasets, a held-out chair and the sine warp."""
import numpy as np
import pytest
import torch

from coalesce_lite.data import build_training_dataset


@pytest.fixture(autouse=True)
def one_torch_thread():
    """One torch thread, a fixed seed. On this shared 2-core machine two threads were as fast
    at best and 2-50x slower when the other core was busy (OpenMP threads waiting on each other)."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    yield
    torch.set_num_threads(old)


def _tiny(category, tmp_path_factory):
    # seeds 0-4: shapes 0-3 train, shape 4 test; chair 1 has a barred back, chair 0 no arms
    return build_training_dataset(category, 5, tmp_path_factory.mktemp(category), n_samples=2048,
                                  resolution=64, progress=False)


@pytest.fixture(scope="session")
def mugs(tmp_path_factory):
    """Five mugs with points and samples (2048 samples, 64^3 grid)."""
    return _tiny("mug", tmp_path_factory)


@pytest.fixture(scope="session")
def chairs(tmp_path_factory):
    """Five chairs with points and samples (2048 samples, 64^3 grid)."""
    return _tiny("chair", tmp_path_factory)


def sine_warped(mesh, amplitude):
    """The paper's sine warp (section 4.3) without its phase: y += amplitude * sin(4 pi z)."""
    out = mesh.copy()
    v = out.vertices.copy()
    v[:, 1] += amplitude * np.sin(4 * np.pi * v[:, 2])
    out.vertices = v
    return out


@pytest.fixture(scope="session")
def chair():
    """Held-out chair 4's mesh (shape metrics tests)."""
    import data_gen
    return data_gen.generate("chair", 4).mesh
