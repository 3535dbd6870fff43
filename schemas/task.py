"""The task file as typed, validated pydantic models (spec/task-format.md, "Task file").

The format is the one of thesis Section 3.7.2 (Listings 3.1-3.3): constraints
between features of objects, the objects' starting poses and the solver's
parameters. Which geometry pairs and constraint types exist, and which keys a
feature of each kind carries, is read from :mod:`cstr.solver.catalogue`; this
module only checks a file against it.

Validation errors raised here are pydantic ``ValidationError``s;
:func:`cstr.schemas.loader.load_task` turns them into
:class:`cstr.solver.errors.InvalidTask` with JSON paths and plain messages.
Checks that concern several keys at once report through :func:`_fail`, which
carries each problem's own location so the loader can name the exact key.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from cstr.schemas.names import SOLVER_NAMES
from cstr.solver.catalogue import (
    CONSTRAINT_TYPES,
    FEATURE_KEYS,
    SIGNED_DISTANCE,
    Bounds,
    constraint_types_for,
    split_geometries,
)

__all__ = [
    "RIGID_TOL",
    "ZERO_VECTOR_TOL",
    "IDENTITY",
    "ISSUES_ERROR",
    "Vec3",
    "Mat4",
    "SolverName",
    "Feature",
    "Constraint",
    "ObjectPose",
    "SolverParams",
    "Task",
    "feature_key_names",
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
"""Pydantic error type of :func:`_fail`; its context ``issues`` holds ``(loc, message)`` pairs."""


def _fail(issues: Sequence[tuple[tuple[str | int, ...], str]]) -> None:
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

SolverName = Literal[SOLVER_NAMES]  # type: ignore[valid-type]
"""The solvers a task may name."""


_MODEL_CONFIG = ConfigDict(
    extra="forbid",
    strict=True,
    allow_inf_nan=False,
    frozen=True,
    use_attribute_docstrings=True,
)


class Feature(BaseModel):
    """A feature (point, line, plane, circle, cylinder, sphere or frame) of one object.

    Coordinates are in the frame of the object ``poseIndex`` names. Which keys
    must be present depends on the feature kind, given by the constraint's
    ``geometries``; :class:`Constraint` checks that against the catalogue.
    """

    model_config = _MODEL_CONFIG

    pose_index: int = Field(alias="poseIndex")
    """Id of the object the feature belongs to."""
    point: Vec3 | None = None
    """A point on the feature (m): a point's position, a line's or cylinder's point on the axis,
    a plane's point, a circle's or sphere's centre."""
    normal: Vec3 | None = None
    """Normal of a plane or circle; need not be unit length, must not be zero."""
    direction: Vec3 | None = None
    """Axis direction of a line or cylinder; need not be unit length, must not be zero."""
    radius: float | None = Field(default=None, gt=0)
    """Radius of a circle, cylinder or sphere (m)."""
    height: float | None = Field(default=None, gt=0)
    """Height of a cylinder, centred on ``point`` (m); unbounded when absent."""
    transformation: Mat4 | None = None
    """Pose of a frame feature relative to its object."""

    @field_validator("normal", "direction")
    @classmethod
    def _nonzero(cls, value: tuple[float, ...] | None) -> tuple[float, ...] | None:
        if value is not None and math.sqrt(sum(x * x for x in value)) <= ZERO_VECTOR_TOL:
            raise PydanticCustomError("zero_vector", "a zero vector is not a direction")
        return value

    def given_keys(self) -> set[str]:
        """File keys of this feature that hold a value (``poseIndex`` excluded)."""
        return {
            info.alias or name
            for name, info in type(self).model_fields.items()
            if name != "pose_index" and getattr(self, name) is not None
        }


def feature_key_names(kind: str) -> list[str]:
    """The file keys a feature of ``kind`` may carry, in a stable order, ``poseIndex`` last.

    Args:
        kind: A feature kind of :data:`cstr.solver.catalogue.FEATURE_KEYS`.

    Returns:
        Key names ordered as the fields of :class:`Feature`, e.g.
        ``["point", "normal", "poseIndex"]`` for a plane.
    """
    keys = FEATURE_KEYS[kind]
    allowed = keys.required | keys.optional
    return [name for name in Feature.model_fields if name in allowed] + ["poseIndex"]


def _names(values: Iterable[str]) -> str:
    return ", ".join(values)


class Constraint(BaseModel):
    """One geometric constraint between a feature of a fixed and of a constrained object.

    ``geometries`` is ``"<fixed kind>_<constrained kind>"`` and ``type`` one of
    the types the catalogue lists for that pair (thesis Tables 2.2, 3.3).
    """

    model_config = _MODEL_CONFIG

    geometries: str = Field(json_schema_extra={"enum": list(CONSTRAINT_TYPES)})
    """The feature pair, ``"<fixed>_<constrained>"``, e.g. ``plane_plane``, ``line_point``."""
    type: str = Field(
        json_schema_extra={
            "enum": sorted({name for types in CONSTRAINT_TYPES.values() for name in types})
        }
    )
    """The constraint type; which types a pair accepts is checked against the catalogue."""
    flip: bool = False
    """Relative direction of directed features (spec/task-format.md, the ``flip`` table)."""
    fixed: Feature
    """The feature of the object the constraint is relative to."""
    constrained: Feature
    """The feature of the object whose pose the constraint restricts."""
    priority: int = Field(default=1, ge=1)
    """1 is the highest priority."""
    name: str | None = None
    """A name used in messages and results."""
    value: float | None = None
    """Exact distance (m) or angle (rad) for types that take bounds."""
    min: float | None = None
    """Lower bound of a distance (m) or angle (rad)."""
    max: float | None = None
    """Upper bound of a distance (m) or angle (rad)."""
    transformation: Mat4 | None = None
    """The target pose of the constrained frame relative to the fixed frame (``transform``)."""

    @field_validator("geometries")
    @classmethod
    def _known_pair(cls, value: str) -> str:
        if value in CONSTRAINT_TYPES:
            return value
        parts = split_geometries(value)
        hint = ""
        if parts is not None and f"{parts[1]}_{parts[0]}" in CONSTRAINT_TYPES:
            hint = f"the fixed feature comes first: did you mean '{parts[1]}_{parts[0]}'? "
        raise PydanticCustomError(
            "geometries",
            "no geometry pair '{pair}' ({hint}valid: {valid})",
            {"pair": value, "hint": hint, "valid": _names(CONSTRAINT_TYPES)},
        )

    @field_validator("type")
    @classmethod
    def _known_type(cls, value: str, info: ValidationInfo) -> str:
        pair = info.data.get("geometries")
        if pair is None:  # the pair itself is invalid and reported already
            return value
        types = constraint_types_for(pair)
        if value not in types:
            raise PydanticCustomError(
                "constraint_type",
                "'{pair}' has no constraint type '{type}' (valid: {valid})",
                {"pair": pair, "type": value, "valid": _names(types)},
            )
        return value

    @model_validator(mode="after")
    def _matches_catalogue(self) -> Constraint:
        issues: list[tuple[tuple[str | int, ...], str]] = []
        kinds = split_geometries(self.geometries)
        assert kinds is not None  # every catalogue pair splits (internal invariant)
        for side, kind, feature in (
            ("fixed", kinds[0], self.fixed),
            ("constrained", kinds[1], self.constrained),
        ):
            keys = FEATURE_KEYS[kind]
            given = feature.given_keys()
            expected = _names(feature_key_names(kind))
            for key in sorted(keys.required - given):
                issues.append(((side, key), f"missing key '{key}' (a {kind} has: {expected})"))
            for key in sorted(given - keys.required - keys.optional):
                issues.append(
                    ((side, key), f"unknown key '{key}' for a {kind} (expected one of: {expected})")
                )
        issues.extend(self._bounds_issues())
        if issues:
            _fail(issues)
        return self

    def _bounds_issues(self) -> list[tuple[tuple[str | int, ...], str]]:
        """Check value/min/max/transformation against the bounds the type takes."""
        bounds = CONSTRAINT_TYPES[self.geometries][self.type]
        given = [key for key in ("value", "min", "max") if getattr(self, key) is not None]
        issues: list[tuple[tuple[str | int, ...], str]] = []
        if bounds is not Bounds.TRANSFORM and self.transformation is not None:
            issues.append(
                (
                    ("transformation",),
                    f"a '{self.type}' constraint takes no 'transformation' (only 'transform' does)",
                )
            )
        if bounds is Bounds.TRANSFORM:
            if self.transformation is None:
                issues.append(
                    (
                        ("transformation",),
                        "missing key 'transformation' (the target pose of "
                        "the constrained frame relative to the fixed frame)",
                    )
                )
            issues.extend(((key,), f"a '{self.type}' constraint takes no '{key}'") for key in given)
        elif bounds is Bounds.NONE:
            issues.extend(((key,), f"a '{self.type}' constraint takes no '{key}'") for key in given)
        elif bounds is Bounds.VALUE_OR_RANGE:
            if not given:
                message = f"a '{self.type}' constraint needs 'value', or 'min' and/or 'max'"
                issues.append(((), message))
            elif self.value is not None and len(given) > 1:
                issues.append((("value",), "give either 'value' or 'min'/'max', not both"))
            if self.min is not None and self.max is not None and self.min > self.max:
                issues.append((("min",), f"min ({self.min:g}) is greater than max ({self.max:g})"))
            if self.type == "distance" and self.geometries not in SIGNED_DISTANCE:
                issues.extend(
                    (
                        (key,),
                        f"a {self.geometries} distance is not signed: it must be >= 0, "
                        f"got {getattr(self, key):g}",
                    )
                    for key in given
                    if getattr(self, key) < 0
                )
            if self.type == "angle":
                issues.extend(
                    ((key,), f"an angle must be in [0, pi] radians, got {getattr(self, key):g}")
                    for key in given
                    if not 0.0 <= getattr(self, key) <= math.pi
                )
        return issues


class ObjectPose(BaseModel):
    """An object of the task and its starting pose (thesis Listing 3.2)."""

    model_config = _MODEL_CONFIG

    id: int
    """The object's id, referred to by features' ``poseIndex`` and by ``fixedPoseId``."""
    name: str | None = None
    """A name used in messages and results."""
    file: str | None = None
    """A mesh file (STL, OBJ, PLY, ...), relative to the task file's folder."""
    transformation: Mat4 = IDENTITY
    """Starting pose of the object in the world frame."""


class SolverParams(BaseModel):
    """Parameters of the iterative solvers' NLopt runs (thesis Listing 3.3, Section 3.5.4).

    The first five keys are the thesis' own; ``f-tol-abs``, ``x-tol-abs``,
    ``max-evals``, ``algorithm`` and ``restarts`` are our extensions. Each
    NLopt run of a solve (one per priority level, and one per restart) gets the
    same limits.
    """

    model_config = _MODEL_CONFIG

    f_tol: float = Field(default=1e-8, ge=0, alias="f-tol")
    """Relative tolerance on the change of the objective function (0 disables it; the default
    is the thesis' evaluation setting, Section 4.7)."""
    x_tol: float = Field(default=1e-8, ge=0, alias="x-tol")
    """Relative tolerance on the change of the optimisation variables (0 disables it; the
    default is the thesis' evaluation setting, Section 4.7)."""
    constraint_tol: float = Field(default=1e-6, ge=0, alias="constraint-tol")
    """Largest violation (m or rad) at which a constraint counts as satisfied."""
    stopval: float = Field(default=1e-6, ge=0, alias="stopval")
    """Stop as soon as a pose satisfying the constraints is closer than this to the
    initial pose (the distance of thesis eq. 3.5)."""
    max_time: float = Field(default=0.05, gt=0, alias="max-time")
    """Time limit of one optimisation (s)."""
    f_tol_abs: float = Field(default=1e-14, ge=0, alias="f-tol-abs")
    """Absolute tolerance on the change of the objective function (0 disables it)."""
    x_tol_abs: float = Field(default=1e-10, ge=0, alias="x-tol-abs")
    """Absolute tolerance on the change of every optimisation variable (0 disables it)."""
    max_evals: int | None = Field(default=None, ge=1, alias="max-evals")
    """Largest number of objective evaluations of one optimisation (no limit when absent)."""
    algorithm: Literal["slsqp", "cobyla"] = "slsqp"
    """NLopt back end: derivative-based SLSQP or derivative-free COBYLA (thesis Section 3.5)."""
    restarts: int = Field(default=0, ge=0)
    """Extra runs from random perturbations of the initial poses (seeded by ``--seed``);
    the best feasible solution is kept."""


class Task(BaseModel):
    """A whole task file: solver, objects, constraints and solver parameters.

    When ``objectPoses`` is empty the objects are those the features'
    ``poseIndex`` values name, at the identity pose (:attr:`objects`).
    """

    model_config = _MODEL_CONFIG

    solver: SolverName = "exact"
    """Which solver to run: exact, quaternions, axis-angles (iterative) or hybrid."""
    fixed_pose_id: int | None = Field(default=None, alias="fixedPoseId")
    """Id of the object that does not move; required when there is more than one object."""
    object_poses: list[ObjectPose] = Field(default_factory=list, alias="objectPoses")
    """The objects and their starting poses."""
    constraints: list[Constraint] = Field(min_length=1)
    """The constraints to satisfy (at least one)."""
    solver_params: SolverParams = Field(default_factory=SolverParams, alias="solver-params")
    """Parameters of the iterative solvers."""
    meta: dict[str, Any] | None = None
    """Free-form data for the user; the only place unknown keys are allowed."""

    @property
    def objects(self) -> tuple[ObjectPose, ...]:
        """The task's objects: ``objectPoses``, or those implied by the features, by id."""
        if self.object_poses:
            return tuple(self.object_poses)
        ids = sorted({f.pose_index for c in self.constraints for f in (c.fixed, c.constrained)})
        return tuple(ObjectPose(id=i) for i in ids)

    @model_validator(mode="after")
    def _cross_check(self) -> Task:
        issues: list[tuple[tuple[str | int, ...], str]] = []
        first_seen: dict[int, int] = {}
        for i, obj in enumerate(self.object_poses):
            if obj.id in first_seen:
                issues.append(
                    (
                        ("objectPoses", i, "id"),
                        f"duplicate object id {obj.id} (also objectPoses[{first_seen[obj.id]}])",
                    )
                )
            else:
                first_seen[obj.id] = i
        ids = [obj.id for obj in self.objects]
        listed = _names(str(i) for i in dict.fromkeys(ids))
        for i, c in enumerate(self.constraints):
            if self.object_poses:
                for side, feature in (("fixed", c.fixed), ("constrained", c.constrained)):
                    if feature.pose_index not in first_seen:
                        issues.append(
                            (
                                ("constraints", i, side, "poseIndex"),
                                f"no object with id {feature.pose_index} (objects: {listed})",
                            )
                        )
            if c.fixed.pose_index == c.constrained.pose_index:
                issues.append(
                    (
                        ("constraints", i, "constrained", "poseIndex"),
                        f"the constrained feature must be on another object than the fixed one "
                        f"(both are on object {c.fixed.pose_index})",
                    )
                )
        if self.fixed_pose_id is None:
            if len(ids) > 1:
                issues.append(
                    (
                        ("fixedPoseId",),
                        f"missing key 'fixedPoseId': required when the task has more than one "
                        f"object (objects: {listed})",
                    )
                )
        elif self.fixed_pose_id not in ids:
            issues.append(
                (("fixedPoseId",), f"no object with id {self.fixed_pose_id} (objects: {listed})")
            )
        if issues:
            _fail(issues)
        return self
