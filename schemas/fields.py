"""Field types shared by the task-file models: vectors, rigid poses, located failures.

:data:`Vec3` and :data:`Mat4` validate numbers before pydantic sees them, so
their messages say what was expected in the file's terms; :func:`fail` raises
one pydantic error that carries several located problems (the loader turns it
into one issue per problem, with its JSON path).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Annotated

from pydantic import BeforeValidator, ConfigDict, Field
from pydantic_core import PydanticCustomError

__all__ = [
    "MODEL_CONFIG",
    "RIGID_TOL",
    "ZERO_VECTOR_TOL",
    "IDENTITY",
    "ISSUES_ERROR",
    "Vec3",
    "Mat4",
    "fail",
]

RIGID_TOL = 1e-6
"""Largest deviation of a pose's rotation block from orthonormal (|R^T R - I|, |det R - 1|),
and of its last row from ``[0, 0, 0, 1]``."""

ZERO_VECTOR_TOL = 1e-12
"""A direction or normal whose length is at most this is treated as the zero vector."""

IDENTITY: tuple[tuple[float, float, float, float], ...] = (
    (1.0, 0.0, 0.0, 0.0),
    (0.0, 1.0, 0.0, 0.0),
    (0.0, 0.0, 1.0, 0.0),
    (0.0, 0.0, 0.0, 1.0),
)
"""The identity pose, the default ``transformation`` of an object."""

ISSUES_ERROR = "cstr_issues"
"""Pydantic error type of :func:`fail`; its context ``issues`` holds ``(loc, message)`` pairs."""


def fail(issues: Sequence[tuple[tuple[str | int, ...], str]]) -> None:
    """Raise one pydantic error that carries several located problems.

    Args:
        issues: ``(loc, message)`` pairs; ``loc`` is relative to the model being
            validated, in file keys (aliases), e.g. ``("fixed", "radius")``.
    """
    summary = "; ".join(
        ".".join(str(part) for part in loc) + ": " + message if loc else message
        for loc, message in issues
    )
    raise PydanticCustomError(ISSUES_ERROR, "{summary}", {"summary": summary, "issues": issues})


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _as_vec3(value: object) -> object:
    """Check that ``value`` is 3 finite numbers and return it as a float tuple."""
    if (
        not isinstance(value, (list, tuple))
        or len(value) != 3
        or not all(_is_number(x) and math.isfinite(x) for x in value)
    ):
        raise PydanticCustomError(
            "vec3", "expected 3 finite numbers, got {got}", {"got": _brief(value)}
        )
    return tuple(float(x) for x in value)


def _as_mat4(value: object) -> object:
    """Check that ``value`` is a rigid 4x4 pose (rows of numbers) and return it as tuples."""
    if (
        not isinstance(value, (list, tuple))
        or len(value) != 4
        or not all(isinstance(row, (list, tuple)) and len(row) == 4 for row in value)
        or not all(_is_number(x) and math.isfinite(x) for row in value for x in row)
    ):
        raise PydanticCustomError(
            "mat4",
            "expected a 4x4 matrix: 4 rows of 4 finite numbers, got {got}",
            {"got": _brief(value)},
        )
    m = tuple(tuple(float(x) for x in row) for row in value)
    last_dev = max(abs(m[3][j] - (1.0 if j == 3 else 0.0)) for j in range(4))
    if last_dev > RIGID_TOL:
        raise PydanticCustomError(
            "mat4_rigid",
            "the last row of a pose must be [0, 0, 0, 1], got {row}",
            {"row": str(list(m[3]))},
        )
    # Orthonormality: every entry of R^T R must match the identity.
    ortho_dev = max(
        abs(sum(m[k][i] * m[k][j] for k in range(3)) - (1.0 if i == j else 0.0))
        for i in range(3)
        for j in range(3)
    )
    if ortho_dev > RIGID_TOL:
        raise PydanticCustomError(
            "mat4_rigid",
            "the rotation block (first 3 rows and columns) is not orthonormal: R^T R differs "
            "from the identity by {dev} (tolerance {tol}; give rotation entries to at "
            "least 7 significant digits)",
            {"dev": f"{ortho_dev:.1e}", "tol": f"{RIGID_TOL:.0e}"},
        )
    det = (
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    )
    if abs(det - 1.0) > RIGID_TOL:
        raise PydanticCustomError(
            "mat4_rigid",
            "the rotation block has determinant {det}, expected +1 (a reflection is not a pose)",
            {"det": f"{det:.6g}"},
        )
    return m


def _brief(value: object, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


Vec3 = Annotated[tuple[float, float, float], BeforeValidator(_as_vec3)]
"""Three finite numbers (a point or a direction in metres / unitless)."""

Mat4 = Annotated[
    tuple[
        tuple[float, float, float, float],
        tuple[float, float, float, float],
        tuple[float, float, float, float],
        tuple[float, float, float, float],
    ],
    BeforeValidator(_as_mat4),
    Field(
        description="A rigid 4x4 homogeneous transformation, row-major: orthonormal rotation "
        "block with determinant +1 and last row [0, 0, 0, 1]."
    ),
]
"""A rigid 4x4 homogeneous pose as 4 rows of 4 floats (checked within :data:`RIGID_TOL`)."""


MODEL_CONFIG = ConfigDict(
    extra="forbid",
    strict=True,
    allow_inf_nan=False,
    frozen=True,
    use_attribute_docstrings=True,
)
"""Configuration of every task-file model: unknown keys refused, no type coercion, no
NaN or infinity, immutable, attribute docstrings as schema descriptions."""
