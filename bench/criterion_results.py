"""Read our Rust benchmark results from a criterion output directory.

`cargo bench -p sim --bench dynamics` writes, per benchmark,
`target/criterion/<group>/<bench>[/<parameter>]/new/estimates.json`; the group is `dynamics`
and the bench names are fk, rnea, crba, aba, crba_cholesky. Absent files simply give no
number (the table then shows "-").
"""

from __future__ import annotations

import json
from pathlib import Path

GROUP = "dynamics"
BENCH_NAMES = ("fk", "rnea", "crba", "aba", "crba_cholesky")


def read_criterion(root: Path, model_stem: str | None = None) -> dict[str, float]:
    """Median time per iteration in µs by bench name, for the `dynamics` group under `root`.

    A bench with a parameter (e.g. `dynamics/fk/amp_humanoid`) is used when one component of its
    parameter path is `model_stem` (or `model_stem.xml`); a bench without one applies to every
    model. Missing or unreadable files are skipped.
    """
    out: dict[str, float] = {}
    group_dir = root / GROUP
    if not group_dir.is_dir():
        return out
    for est in sorted(group_dir.glob("**/new/estimates.json")):
        parts = est.relative_to(group_dir).parts[:-2]  # drop "new/estimates.json"
        if not parts or parts[0] not in BENCH_NAMES:
            continue
        name, params = parts[0], "/".join(parts[1:])
        if params and model_stem is not None and not _names_model(parts[1:], model_stem):
            continue
        try:
            data = json.loads(est.read_text())
            ns = float(data["median"]["point_estimate"])
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if name not in out or params:  # a model-specific result wins over a generic one
            out[name] = ns / 1e3
    return out


def _names_model(components: tuple[str, ...], model_stem: str) -> bool:
    return any(c in (model_stem, f"{model_stem}.xml") for c in components)
