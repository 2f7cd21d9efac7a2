"""The client's own constants, defined once (the server's defaults live in the server: fields
left at 0 or unset in a SessionConfig take them, and the session spec echoes what is in force).
"""

from __future__ import annotations

from pathlib import Path

#: Repository root (the folder holding Cargo.toml): configs/, datasets/, models/, target/.
REPO_ROOT = Path(__file__).resolve().parent.parent

#: An episode succeeds when its mean global body position error stays at or below this (m),
#: in training statistics and evaluations alike.
SUCCESS_THRESHOLD_M = 0.5
