"""Pydantic models of cstr's task and result files (spec/task-format.md).

Importing this package is cheap: the models live in :mod:`cstr.schemas.task`
and :mod:`cstr.schemas.result`, which import pydantic, and are imported only
by the code that needs them.
"""

__all__: list[str] = []
