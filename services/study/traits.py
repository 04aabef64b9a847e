"""A simulated subject's traits, each declared once: its default, the range it is drawn
from and where that range comes from, on the dataclass field itself.

    @dataclass(frozen=True)
    class SubjectParams:
        reaction_delay_s: float = trait(0.25, 0.20, 0.35, "simple visual RT ...")

``trait_ranges(cls)`` reads the ranges back, in field order; ``draw(cls, rng)`` draws
one subject, every trait uniformly in its range, in that order (so a subject's seed
gives the same person as long as the fields keep their order). Pure Python.
"""

from __future__ import annotations

import dataclasses

import numpy as np


def trait(default: float, lo: float, hi: float, source: str):
    """A field: ``default`` when not drawn, drawn uniformly in ``[lo, hi]``; ``source``
    says where the range comes from ("model" for a modelling choice)."""
    if not lo <= default <= hi:
        raise ValueError(f"trait default {default} outside its range [{lo}, {hi}]")
    return dataclasses.field(default=default, metadata={"range": (lo, hi), "source": source})


def trait_ranges(cls) -> dict[str, tuple[tuple[float, float], str]]:
    """{name: ((lo, hi), source)} of every trait of ``cls``, in field order."""
    return {
        f.name: (f.metadata["range"], f.metadata["source"])
        for f in dataclasses.fields(cls)
        if "range" in f.metadata
    }


def draw(cls, rng: np.random.Generator):
    """One ``cls`` with every trait drawn uniformly from its range, in field order."""
    return cls(
        **{name: float(rng.uniform(lo, hi)) for name, ((lo, hi), _src) in trait_ranges(cls).items()}
    )
