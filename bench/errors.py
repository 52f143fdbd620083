"""The two ways a bench command ends early, each with its own exit code."""


class BenchError(Exception):
    """Base class; `exit_code` is what the command-line tool returns."""

    exit_code = 1


class BadInput(BenchError):
    """A file, option or port given to the bench is wrong. The message is one line."""

    exit_code = 2


class RunAborted(BenchError):
    """The run could not finish: link lost, table fault, interrupted."""

    exit_code = 3
