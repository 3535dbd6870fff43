"""The ``cstr`` command-line application (click), one module per subcommand.

The commands are thin: they parse arguments, call :mod:`cstr.schemas` and
:mod:`cstr.solver`, write files and render summaries. Heavy libraries are
imported inside the commands that use them, so ``cstr --help`` starts fast.
"""

__all__: list[str] = []
