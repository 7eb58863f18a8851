"""Fixtures shared by the test modules."""

from __future__ import annotations

import os

import pytest
import torch

# The ONNX export ends every training and takes about 10 s a process on a CPU; tests that train for other reasons
# skip it (hgait train's --no-onnx, whose env var child processes inherit). test_onnx.py tests the export and the flag.
os.environ["HGAIT_ONNX"] = "0"


@pytest.fixture
def one_thread():
    """Tiny tensors: one intra-op thread is fastest, and immune to a loaded machine's oversubscription."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
