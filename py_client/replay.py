"""FIFO replay buffer of past policy samples for the discriminators (negatives)."""

from __future__ import annotations

import numpy as np
import torch


class ReplayBuffer:
    """A ring buffer of named float32 tensors with a common leading (sample) dimension.

    ``add`` writes a batch over the oldest entries; ``sample`` draws uniformly (with
    replacement) among the stored ones. Its whole content is in ``state_dict()``.
    """

    def __init__(self, capacity: int):
        """`capacity`: samples kept (the buffer is allocated lazily at the first add)."""
        if capacity < 1:
            raise ValueError("replay capacity must be >= 1")
        self.capacity = int(capacity)
        self.data: dict[str, torch.Tensor] = {}
        self.head = 0  # next slot to write
        self.size = 0  # stored samples

    def __len__(self) -> int:
        return self.size

    def add(self, batch: dict[str, torch.Tensor]) -> None:
        """Append the samples of `batch` (every value shaped [n, ...], same n)."""
        n = {v.shape[0] for v in batch.values()}
        if len(n) != 1:
            raise ValueError(f"replay batch entries have different lengths {n}")
        (n,) = n
        if not self.data:
            self.data = {
                k: torch.zeros((self.capacity, *v.shape[1:]), dtype=torch.float32)
                for k, v in batch.items()
            }
        if set(batch) != set(self.data):
            raise ValueError(f"replay keys {sorted(batch)} != {sorted(self.data)}")
        if n >= self.capacity:
            batch = {k: v[-self.capacity :] for k, v in batch.items()}
            n = self.capacity
        idx = (self.head + torch.arange(n)) % self.capacity
        for k, v in batch.items():
            self.data[k][idx] = v.detach().to(torch.float32)
        self.head = int((self.head + n) % self.capacity)
        self.size = min(self.capacity, self.size + n)

    def sample(self, n: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """`n` samples drawn uniformly with replacement using `rng`."""
        if self.size == 0:
            raise ValueError("sampling from an empty replay buffer")
        idx = torch.from_numpy(rng.integers(0, self.size, size=n))
        return {k: v[idx] for k, v in self.data.items()}

    def state_dict(self) -> dict:
        """The stored samples (only the filled part) and the write position."""
        return {
            "capacity": self.capacity,
            "head": self.head,
            "size": self.size,
            "data": {k: v[: self.size].clone() for k, v in self.data.items()},
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore from `state_dict()`'s output."""
        self.capacity = int(state["capacity"])
        self.head = int(state["head"])
        self.size = int(state["size"])
        self.data = {}
        for k, v in state["data"].items():
            buf = torch.zeros((self.capacity, *v.shape[1:]), dtype=torch.float32)
            buf[: self.size] = v
            self.data[k] = buf
