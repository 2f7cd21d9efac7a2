"""NumPy views of the server's responses as PyTorch tensors, for the learner (the client
library itself, client.py and vec_env.py, does not import PyTorch)."""

from __future__ import annotations

import warnings

import numpy as np
import torch


def as_torch(a: np.ndarray) -> torch.Tensor:
    """A tensor sharing `a`'s memory (read-only arrays too: do not write to the result)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "the given NumPy array is not writable"
        return torch.from_numpy(a)
