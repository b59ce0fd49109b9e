"""Errors raised for user mistakes and refused designs.

Every user-facing error is a :class:`GncError`; the command line prints its message as one line on
stderr and exits with status 2 (no traceback).
"""


class GncError(Exception):
    """Base class of errors the command line reports as one line (exit status 2)."""


class ParameterError(GncError, ValueError):
    """A parameter is unknown, not a number, or outside its domain.

    The message always names the parameter and the rule it broke, e.g.
    ``parameter 'T': must be > 0 (got -1)``.
    """

    def __init__(self, name, rule, value=None):
        self.name, self.rule, self.value = name, rule, value
        got = "" if value is None else f" (got {value!r})"
        super().__init__(f"parameter '{name}': {rule}{got}")


class DesignError(GncError, ValueError):
    """A design that cannot be realised (non-stabilisable pair, negative gain, ...)."""


class SimulationError(GncError, RuntimeError):
    """A simulation produced NaN or Inf; the message names the step and the state."""


class OutputExistsError(GncError, FileExistsError):
    """Refusal to write into a non-empty folder (or over a file) without ``force``.

    The message speaks Python (``pass force=True``); :meth:`cli_message` is the same refusal for
    a command-line user (``use --force``).
    """

    def cli_message(self):
        """The message as the CLI prints it: the Python keyword becomes the flag."""
        return str(self).replace("pass force=True", "use --force")


class ModelError(GncError, ValueError):
    """A model built wrongly: non-scalar dynamics, an undeclared symbol, an unknown domain,
    values of the wrong length or with unknown names, an algebraic loop in a composition.

    The message names the variable and the fix, e.g. ``model 'boat': symbol 'd' is not declared;
    declare it with m.param('d', default)``.
    """
