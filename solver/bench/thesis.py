"""The thesis' published evaluation figures (Chapter 4, Tables 4.5-4.8), as data.

Every runtime is ``(mean, spread)`` in milliseconds as printed in the thesis
(``0.6 ± 0.1``), or ``None`` where the thesis prints "–" or "N/A". The
thesis measured 10,000 iterations per figure on a 4.0 GHz Intel Core i7-6700K
with a C++ implementation (Section 4.7.2); our figures come from Python on
the machine the bench runs on, so ratios measured in one run compare solvers,
and the thesis column is a reference, not a target.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = [
    "Published",
    "Table45Row",
    "Table46Row",
    "Table47Row",
    "Table48Row",
    "TABLE_4_5",
    "TABLE_4_6",
    "TABLE_4_7",
    "TABLE_4_8",
    "THESIS_SAMPLES",
    "THESIS_MACHINE",
]

Published = tuple[float, float] | None
"""A published runtime ``(mean, spread)`` in ms, or None ("–", "N/A")."""

THESIS_SAMPLES = 10_000
"""Iterations behind every thesis figure (Section 4.7.2)."""

THESIS_MACHINE = "Intel Core i7-6700K 4.0 GHz, 16 GB RAM, C++ (NLopt)"
"""The machine of the thesis' measurements (Section 4.7.2)."""


class Table45Row(NamedTuple):
    """Table 4.5: solving geometric constraints in operational space."""

    key: str
    label: str
    constraints: int
    dof: int
    iterative: Published
    exact: Published
    hybrid: Published


class Table46Row(NamedTuple):
    """Table 4.6: geometric constraints with environment constraints and goals.

    ``slug`` names the scenario file ``tasks/robots/table46_<slug>.json``.
    """

    slug: str
    label: str
    dimensions: int
    levels: int
    cobyla: Published
    slsqp: Published
    hybrid: Published
    collision: bool


class Table47Row(NamedTuple):
    """Table 4.7: convergence (%) and mean runtime (ms) from random start configurations.

    ``slug`` names the scenario file ``tasks/robots/table47_<slug>.json``.
    """

    slug: str
    label: str
    iterative_convergence: float
    iterative_ms: float
    hybrid_convergence: float
    hybrid_ms: float


class Table48Row(NamedTuple):
    """Table 4.8: runtime of control frameworks, one and two plane-plane constraints.

    ``ours`` is the solver of this bench that plays the row's role (None: no
    counterpart run here); ``output`` is ``x`` (Cartesian pose) or ``q`` (joints).
    """

    label: str
    output: str
    one: Published
    two: Published
    ours: str | None


TABLE_4_5: tuple[Table45Row, ...] = (
    Table45Row("A", "A. Plane Distance", 1, 3, (0.6, 0.1), (0.05, 0.01), (0.10, 0.01)),
    Table45Row("B", "B. Seam welding", 1, 3, (0.8, 0.1), (0.06, 0.01), (0.10, 0.01)),
    Table45Row("C", "C. Cylinder Grasp", 4, 1, (0.8, 0.1), (0.06, 0.01), (0.12, 0.01)),
    Table45Row("D", "D. Cup Grasp", 4, 1, (1.2, 0.2), (0.06, 0.01), (0.10, 0.01)),
    Table45Row("E", "E. Tray Grasp", 3, 0, (2.0, 0.2), (0.06, 0.01), (1.10, 0.10)),
    Table45Row("F", "F. Tray with object", 4, 8, None, (0.17, 0.01), None),
)
"""Thesis Table 4.5 (runtimes in ms)."""

TABLE_4_6: tuple[Table46Row, ...] = (
    Table46Row("plane_distance", "Plane Distance", 2, 1, (0.6, 0.1), None, (0.1, 0.01), False),
    Table46Row(
        "cylinder_grasp", "Cylinder Grasp", 5, 1, (0.8, 0.1), (0.5, 0.1), (0.1, 0.01), False
    ),
    Table46Row("cup_grasp", "Cup Grasp", 6, 1, (1.2, 0.2), (0.35, 0.1), (0.1, 0.01), False),
    Table46Row("cup_grasp_lwr", "Cup Grasp (LWR)", 6, 1, None, (0.65, 0.3), None, False),
    Table46Row("tray_grasping_dual", "Tray Grasping (Dual)", 12, 2, (3.0, 0.2), None, None, False),
    Table46Row(
        "pick_place_manipulability",
        "Pick-Place + Manipulability",
        7,
        3,
        (2.5, 0.3),
        None,
        None,
        False,
    ),
    Table46Row("cup_collision", "Cup + Collision", 12, 2, (2.3, 0.3), (0.8, 0.3), (1.1, 0.1), True),
    Table46Row("cylinder_collision", "Cylinder + Collision", 11, 2, None, (1.7, 0.2), None, True),
    Table46Row(
        "cup_collision_lwr",
        "Cup + Collision (LWR)",
        13,
        2,
        (3.3, 0.3),
        (1.6, 0.3),
        (2.0, 0.1),
        True,
    ),
    Table46Row(
        "tray_hold_collisions_dual",
        "Tray Hold + Collisions (Dual)",
        26,
        2,
        (15.0, 3.0),
        None,
        None,
        True,
    ),
)
"""Thesis Table 4.6 (runtimes in ms; its hybrid column used COBYLA)."""

TABLE_4_7: tuple[Table47Row, ...] = (
    Table47Row("plane_distance", "Plane distance", 79.4, 3.07, 93.0, 1.06),
    Table47Row("cup_grasping", "Cup grasping", 58.2, 6.63, 83.1, 2.97),
    Table47Row("tray_grasping", "Tray grasping", 19.2, 2.43, 100.0, 0.16),
    Table47Row("cup_grasping_lwr", "Cup grasping (LWR)", 82.2, 8.17, 91.5, 3.36),
    Table47Row("tray_grasping_lwr", "Tray grasping (LWR)", 24.4, 5.04, 99.9, 0.20),
)
"""Thesis Table 4.7 (convergence in %, mean runtime in ms over 10,000 random starts)."""

TABLE_4_8: tuple[Table48Row, ...] = (
    Table48Row("Iterative (GN solver)", "x", (3.21, 0.70), (3.89, 0.50), None),
    Table48Row("Iterative (NLOpt)", "x", (0.54, 0.07), (0.62, 0.08), "iterative_x"),
    Table48Row("Exact", "x", (0.05, 0.01), (0.06, 0.01), "exact"),
    Table48Row("Hybrid", "x", (0.10, 0.01), (0.11, 0.01), None),
    Table48Row("TSID", "q", (0.50, 0.10), (0.50, 0.10), None),
    Table48Row("WBCF", "q", (0.80, 0.10), (0.80, 0.10), None),
    Table48Row("Iterative (GN solver)", "q", (4.00, 1.00), (5.00, 0.80), None),
    Table48Row("Iterative (NLOpt)", "q", (0.80, 0.10), (0.90, 0.10), "iterative_q"),
    Table48Row("Exact + IK", "q", (0.28, 0.03), (0.29, 0.03), "exact_ik"),
)
"""Thesis Table 4.8 (runtimes in ms; tolerance of task errors 1e-6)."""
