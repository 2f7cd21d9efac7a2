"""Discriminators of the three algorithms, on the shared base (base.py).

``make_discriminator(cfg, local_dim, global_dim)`` builds the one ``cfg.algo`` names:
amp -> AMPDiscriminator, adaptive -> AdaptiveDiscriminator, hier -> HierarchicalDiscriminator.
"""

from __future__ import annotations

from py_client.discriminators.adaptive import AdaptiveDiscriminator
from py_client.discriminators.amp import AMPDiscriminator
from py_client.discriminators.base import Discriminator
from py_client.discriminators.hierarchical import HierarchicalDiscriminator

CLASSES = {
    "amp": AMPDiscriminator,
    "adaptive": AdaptiveDiscriminator,
    "hier": HierarchicalDiscriminator,
}


def make_discriminator(cfg, local_dim: int, global_dim: int) -> Discriminator:
    """The discriminator of algorithm ``cfg.algo`` for the session's feature sizes."""
    return CLASSES[cfg.algo](cfg, local_dim, global_dim)


__all__ = [
    "AMPDiscriminator",
    "AdaptiveDiscriminator",
    "Discriminator",
    "HierarchicalDiscriminator",
    "make_discriminator",
]
