"""Exceptions of cstr: one root, subclasses that carry what a user needs.

The CLI maps :class:`InputError` to exit code 2 and :class:`NoSolution`
(and its subclasses) to exit code 1 (spec/task-format.md, "Exit codes").
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = [
    "CstrError",
    "InputError",
    "InvalidTask",
    "ValidationIssue",
    "NoSolution",
    "InconsistentConstraints",
    "UnsupportedCombination",
    "UnorderableObjects",
    "UnsupportedSolver",
    "UnknownName",
    "UnknownRobot",
    "UnknownTool",
    "UnknownFrame",
]


class CstrError(Exception):
    """Root of every error cstr raises on purpose."""


class ValidationIssue:
    """One problem found in an input file: where it is and what was expected."""

    __slots__ = ("path", "message")

    def __init__(self, path: str, message: str) -> None:
        self.path = path
        self.message = message

    def __str__(self) -> str:
        return f"{self.path}: {self.message}" if self.path else self.message

    def __repr__(self) -> str:
        return f"ValidationIssue({self.path!r}, {self.message!r})"


class InputError(CstrError):
    """The user's input is invalid (exit code 2)."""


class InvalidTask(InputError):
    """A task file failed validation; ``issues`` lists every problem found."""

    def __init__(self, file: str, issues: Sequence[ValidationIssue]) -> None:
        self.file = file
        self.issues = tuple(issues)
        lines = "\n".join(f"  {issue}" for issue in self.issues)
        super().__init__(f"{file}: invalid task file\n{lines}")


class NoSolution(CstrError):
    """Valid input without a solution (exit code 1); ``status`` names why."""

    status = "infeasible"


class InconsistentConstraints(NoSolution):
    """Two constraints contradict each other (thesis Section 3.4.1)."""

    status = "inconsistent"

    def __init__(self, first: str, second: str, reason: str) -> None:
        self.first = first
        self.second = second
        self.reason = reason
        super().__init__(f"constraints {first} and {second} contradict each other: {reason}")


class UnsupportedCombination(NoSolution):
    """The exact solver has no combination rule or manifold for a constraint set."""

    status = "unsupported"

    def __init__(self, names: Sequence[str], reason: str) -> None:
        self.names = tuple(names)
        self.reason = reason
        joined = ", ".join(self.names)
        super().__init__(
            f"the exact solver cannot solve constraints {joined}: {reason} "
            "(an iterative solver, 'quaternions' or 'hybrid', accepts any constraint set)"
        )


class UnorderableObjects(NoSolution):
    """Constrained objects depend on each other in a cycle the exact solver cannot order."""

    status = "unsupported"

    def __init__(self, objects: Sequence[str]) -> None:
        self.objects = tuple(objects)
        super().__init__(
            "the exact solver cannot order objects "
            + ", ".join(self.objects)
            + ": their constraints form a cycle (use the 'hybrid' solver)"
        )


class UnsupportedSolver(NoSolution):
    """The task asks for a solver that cstr does not have yet."""

    status = "unsupported"

    def __init__(self, name: str, available: tuple[str, ...], context: str = "") -> None:
        self.name = name
        self.available = available
        where = f" {context}" if context else ""
        super().__init__(
            f"the '{name}' solver is not available{where} yet; use "
            + ", ".join(f"'{a}'" for a in available)
        )


class UnknownName(InputError):
    """A name (robot, tool, frame, ...) that is not among the available ones."""

    kind = "name"

    def __init__(self, name: str, available: Sequence[str], where: str = "") -> None:
        self.name = name
        self.available = tuple(available)
        prefix = f"{where}: " if where else ""
        super().__init__(
            f"{prefix}unknown {self.kind} '{name}'; available: " + ", ".join(self.available)
        )


class UnknownRobot(UnknownName):
    """A robot model name that cstr does not ship."""

    kind = "robot"


class UnknownTool(UnknownName):
    """A tool name that is not in robots/tools/."""

    kind = "tool"


class UnknownFrame(UnknownName):
    """A frame (link, joint or tool feature) name that the robot or tool does not have."""

    kind = "frame"


class UnknownFeature(UnknownFrame):
    """A feature name that a tool does not have (an :class:`UnknownFrame` of a tool)."""

    kind = "feature"


__all__ += ["UnknownFeature"]
