"""Versioned training checkpoints: one ``torch.save`` dict per file, written atomically.

A checkpoint (format ``FORMAT_VERSION``) holds everything needed to continue a run exactly:

    format_version, iteration (completed iterations), global_step (env transitions),
    config (config.to_dict), git (revision), ppo (actor, critic, both Adam states),
    obs_norm (running mean/std), disc (networks, normalisers, alpha or weight logits),
    disc_optim (its optimisers), replay (policy samples), rng (Python, NumPy, PyTorch
    global and the action-sampling generator), timing (wall time so far)

Files are ``<run>/checkpoints/ckpt_<iteration:06d>.pt``; ``latest`` finds the newest.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

FORMAT_VERSION = 1


def checkpoint_path(run_dir: Path, iteration: int) -> Path:
    """<run_dir>/checkpoints/ckpt_<iteration:06d>.pt"""
    return Path(run_dir) / "checkpoints" / f"ckpt_{iteration:06d}.pt"


def save(path: Path, state: dict, keep: int = 0) -> Path:
    """Write `state` (with format_version added) to `path` atomically (temp file + rename).

    With keep > 0, only the newest `keep` checkpoints of that folder are kept."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".pt.tmp")
    torch.save({"format_version": FORMAT_VERSION, **state}, tmp)
    os.replace(tmp, path)
    if keep > 0:
        for old in sorted(path.parent.glob("ckpt_*.pt"))[:-keep]:
            old.unlink()
    return path


def latest(run_dir: Path) -> Path | None:
    """The newest checkpoint of a run directory, or None."""
    files = sorted((Path(run_dir) / "checkpoints").glob("ckpt_*.pt"))
    return files[-1] if files else None


def resolve(path: Path) -> Path:
    """A checkpoint file from a file or a run directory (its newest checkpoint)."""
    path = Path(path)
    if path.is_dir():
        found = latest(path)
        if found is None:
            raise FileNotFoundError(f"no checkpoint in {path / 'checkpoints'}")
        return found
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} not found")
    return path


def load(path: Path) -> dict:
    """Read a checkpoint (file or run directory); ValueError for an unknown format version."""
    path = resolve(path)
    state = torch.load(path, map_location="cpu", weights_only=False)
    version = state.get("format_version")
    if version != FORMAT_VERSION:
        raise ValueError(f"{path}: checkpoint format {version}, this code reads {FORMAT_VERSION}")
    state["path"] = str(path)
    return state


def run_dir_of(path: Path) -> Path:
    """The run directory a checkpoint file belongs to (<run>/checkpoints/ckpt_*.pt)."""
    path = resolve(path)
    return path.parent.parent
