"""Failure-weighted episode starts: the clips the policy tracks worst get more episodes.

A training session lasts ``checkpoint_every`` iterations (train.py recreates it at every
checkpoint boundary, for exact resume). When a window of iterations ends, the next session's
``SessionConfig.clip_weights`` are

    w_c = (1 - beta) * b_c + beta * e_c / sum_k e_k

with
  - b_c the dataset's normalised clip weights (as the first session's spec echoes them),
  - e_c the mean per-step pose error (m, DESIGN.md) of the window's training transitions whose
    reference was clip c (a clip with no transition in the window keeps its last e_c),
  - beta = ``env.clip_reweight`` in [0, 1]: 0 keeps the dataset's weights, 1 draws clips by
    their share of the error alone.

Every clip keeps at least (1 - beta) b_c of the episodes, so the clips that are already tracked
well are still practised. This is the idea of PHC's and PM3's re-sampling of failed motions,
with the tracking error as the measure of failure. Only where episodes start changes: the
discriminators' reference samples and the evaluation keep the dataset's weights.
"""

from __future__ import annotations

import numpy as np


class ClipReweighter:
    """Per-clip error of the current window and the clip weights of the next session."""

    def __init__(self, mix: float):
        if not 0.0 <= mix <= 1.0:
            raise ValueError(f"clip_reweight must be in [0, 1], got {mix}")
        self.mix = float(mix)
        self.base: np.ndarray | None = None  # dataset weights; known after the first session
        self.error = np.zeros(0)  # e_c of the last window that saw clip c (m)
        self.error_sum = np.zeros(0)  # this window's sums and counts per clip
        self.count = np.zeros(0, np.int64)

    def attach(self, dataset_weights) -> None:
        """Take the dataset's weights from the first session's spec (later calls do nothing)."""
        if self.base is not None or len(dataset_weights) == 0:
            return
        self.base = np.asarray(dataset_weights, np.float64)
        n = len(self.base)
        self.error, self.error_sum, self.count = np.zeros(n), np.zeros(n), np.zeros(n, np.int64)

    def observe(self, clips: np.ndarray, pose_error: np.ndarray) -> None:
        """Add transitions: the clip index of each one's reference and its pose error (m)."""
        if self.base is None:
            return
        clips = np.asarray(clips, np.int64).ravel()
        np.add.at(self.error_sum, clips, np.asarray(pose_error, np.float64).ravel())
        np.add.at(self.count, clips, 1)

    def window_error(self) -> np.ndarray:
        """e_c with this window's transitions where there are some (the last e_c elsewhere)."""
        seen = self.count > 0
        e = self.error.copy()
        e[seen] = self.error_sum[seen] / self.count[seen]
        return e

    def next_weights(self) -> list[float]:
        """Close the window and return the next session's clip_weights ([] = the dataset's)."""
        if self.base is None or self.mix == 0.0:
            return []
        self.error = self.window_error()
        self.error_sum[:] = 0.0
        self.count[:] = 0
        total = self.error.sum()
        if not total > 0.0:
            return self.base.tolist()
        return ((1.0 - self.mix) * self.base + self.mix * self.error / total).tolist()

    def state_dict(self) -> dict:
        return {
            "mix": self.mix,
            "base": None if self.base is None else self.base.tolist(),
            "error": self.error.tolist(),
            "error_sum": self.error_sum.tolist(),
            "count": self.count.tolist(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.mix = float(state["mix"])
        self.base = None if state["base"] is None else np.asarray(state["base"], np.float64)
        self.error = np.asarray(state["error"], np.float64)
        self.error_sum = np.asarray(state["error_sum"], np.float64)
        self.count = np.asarray(state["count"], np.int64)
