"""Cell types and material constants of the paper's soft robots.

Horibe et al., "Severe Damage Recovery in Evolving Soft Robots through Differentiable
Programming", section 2.1: four voxel materials (after Cheney et al. 2014) plus empty.
The constants are those of the Voxelyze setup the authors ran (see DESIGN.md): every
material has density 1e6 kg/m^3 and Poisson ratio 0.35 on a 1 mm lattice; muscles differ
from soft tissue only by their coefficient of thermal expansion.
"""

from __future__ import annotations

from dataclasses import dataclass

EMPTY, SOFT, BONE, MUSCLE, MUSCLE_COUNTER = 0, 1, 2, 3, 4
NUM_CELL_TYPES = 5  # including empty


@dataclass(frozen=True)
class Material:
    """One voxel material as Voxelyze sees it."""

    id: int
    name: str  # short machine name, used in tables and .vxa palettes
    label: str  # the paper's words
    colour: tuple[float, float, float]  # RGB in [0, 1], the paper's colour
    youngs_modulus: float = 1e7  # Pa
    density: float = 1e6  # kg/m^3
    poisson_ratio: float = 0.35
    cte: float = 0.0  # coefficient of thermal expansion, 1/degree
    static_friction: float = 1.0
    kinetic_friction: float = 0.5


# Index = cell type id. Entry 0 (empty) exists so colours and names index uniformly.
CELL_TYPES: tuple[Material, ...] = (
    Material(EMPTY, "empty", "empty", (1.0, 1.0, 1.0), youngs_modulus=0.0, density=0.0),
    Material(SOFT, "soft", "soft passive (light blue)", (0.45, 0.78, 0.96)),
    Material(BONE, "bone", "stiff passive, bone (dark blue)", (0.05, 0.20, 0.70),
             youngs_modulus=5e7),
    Material(MUSCLE, "muscle", "muscle, in phase (red)", (0.90, 0.12, 0.12), cte=0.01),
    Material(MUSCLE_COUNTER, "muscle_counter", "muscle, counter phase (green)",
             (0.15, 0.70, 0.20), cte=-0.01),
)

NAMES: tuple[str, ...] = tuple(m.name for m in CELL_TYPES)


def material(key: int | str) -> Material:
    """Look a cell type up by id (0-4) or name; unknown keys raise a ValueError naming them."""
    if isinstance(key, str):
        for m in CELL_TYPES:
            if m.name == key:
                return m
        raise ValueError(f"unknown material {key!r}; known: {', '.join(NAMES)}")
    if isinstance(key, bool) or not isinstance(key, int) or not 0 <= key < NUM_CELL_TYPES:
        raise ValueError(f"unknown material id {key!r}; ids are 0-{NUM_CELL_TYPES - 1} ({', '.join(NAMES)})")
    return CELL_TYPES[key]


def colour_table():
    """(5, 3) float array of RGB colours indexed by cell type id."""
    import numpy as np

    return np.array([m.colour for m in CELL_TYPES], dtype=np.float64)


def property_table(field: str):
    """(5,) float array of one Material field (e.g. 'youngs_modulus', 'cte') by cell type id."""
    import numpy as np

    if field not in Material.__dataclass_fields__ or field in ("id", "name", "label", "colour"):
        raise ValueError(f"{field!r} is not a numeric material property")
    return np.array([getattr(m, field) for m in CELL_TYPES], dtype=np.float64)
