"""Exceptions with a contract: the CLI turns them into one-line messages and exit codes."""


class FrictuneError(Exception):
    """Base class of every error frictune raises on purpose."""

    exit_code = 1


class InputError(FrictuneError, ValueError):
    """Bad user input (file, column, parameter, gain): exit code 2 from the CLI."""

    exit_code = 2


class VerificationError(FrictuneError):
    """A result that fails its verification or spec: exit code 3 from the CLI."""

    exit_code = 3
