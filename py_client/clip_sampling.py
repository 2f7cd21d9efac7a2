"""Failure-weighted episode starts: the clips the policy fails on most get more episodes.

A training session lasts ``checkpoint_every`` iterations (train.py recreates it at every
checkpoint boundary, for exact resume). When a window of iterations ends, the next session's
``SessionConfig.clip_weights`` are

    w_c = (1 - beta) * b_c + beta * h_c / sum_k h_k

with
  - b_c the dataset's normalised clip weights (as the first session's spec echoes them),
  - h_c the failure hazard of clip c: the fraction of the window's training transitions on
    clip c (their reference was clip c) that ended the episode by termination (a fall, or
    tracking termination). A clip with no transition in the window keeps its last h_c,
  - beta = ``env.clip_reweight`` in [0, 1]: 0 keeps the dataset's weights, 1 draws clips by
    their share of the failures alone.

Every clip keeps at least (1 - beta) b_c of the episodes, so the clips that are already tracked
well are still practised. While no transition terminates (termination off, or no failures),
the weights are the dataset's. This is the idea of PHC's and PM3's re-sampling of the motions
they fail on, with termination per control step as the measure: the mean pose error of the
transitions does not separate the clips, because termination cuts each failing episode off
at 0.5 m (a 30-minute run with it moved the weights by 0.04 from 1/3). Only where episodes
start changes: the discriminators' reference samples and the evaluation keep the dataset's
weights.
"""

from __future__ import annotations

import numpy as np


class ClipReweighter:
    """Per-clip failure hazard of the current window and the clip weights of the next
    session."""

    def __init__(self, mix: float):
        if not 0.0 <= mix <= 1.0:
            raise ValueError(f"clip_reweight must be in [0, 1], got {mix}")
        self.mix = float(mix)
        self.base: np.ndarray | None = None  # dataset weights; known after the first session
        self.hazard = np.zeros(0)  # h_c of the last window that saw clip c
        self.failures = np.zeros(0, np.int64)  # this window's terminations and transitions
        self.count = np.zeros(0, np.int64)

    def attach(self, dataset_weights) -> None:
        """Take the dataset's weights from the first session's spec (later calls do nothing)."""
        if self.base is not None or len(dataset_weights) == 0:
            return
        self.base = np.asarray(dataset_weights, np.float64)
        n = len(self.base)
        self.hazard = np.zeros(n)
        self.failures, self.count = np.zeros(n, np.int64), np.zeros(n, np.int64)

    def observe(self, clips: np.ndarray, terminated: np.ndarray) -> None:
        """Add transitions: the clip index of each one's reference and whether it terminated."""
        if self.base is None:
            return
        clips = np.asarray(clips, np.int64).ravel()
        np.add.at(self.failures, clips, np.asarray(terminated, bool).ravel())
        np.add.at(self.count, clips, 1)

    def window_hazard(self) -> np.ndarray:
        """h_c with this window's transitions where there are some (the last h_c elsewhere)."""
        seen = self.count > 0
        h = self.hazard.copy()
        h[seen] = self.failures[seen] / self.count[seen]
        return h

    def next_weights(self) -> list[float]:
        """Close the window and return the next session's clip_weights ([] = the dataset's)."""
        if self.base is None or self.mix == 0.0:
            return []
        self.hazard = self.window_hazard()
        self.failures[:] = 0
        self.count[:] = 0
        total = self.hazard.sum()
        if not total > 0.0:
            return self.base.tolist()
        return ((1.0 - self.mix) * self.base + self.mix * self.hazard / total).tolist()

    def state_dict(self) -> dict:
        return {
            "mix": self.mix,
            "base": None if self.base is None else self.base.tolist(),
            "hazard": self.hazard.tolist(),
            "failures": self.failures.tolist(),
            "count": self.count.tolist(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.mix = float(state["mix"])
        self.base = None if state["base"] is None else np.asarray(state["base"], np.float64)
        self.hazard = np.asarray(state["hazard"], np.float64)
        self.failures = np.asarray(state["failures"], np.int64)
        self.count = np.asarray(state["count"], np.int64)
